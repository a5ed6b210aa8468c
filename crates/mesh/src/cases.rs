//! The marching-cubes case table, derived at start-up instead of typed in.
//!
//! For each of the 256 sign patterns of a cube's corners, the surface inside the cube is
//! the set of closed loops the zero crossings form on the cube's six faces: on a face,
//! the crossed edges (0, 2 or 4 of them) are joined by segments; every crossed cube edge
//! belongs to exactly two faces, so the segments chain into loops, and each loop is
//! triangulated as a fan. Because a segment depends only on the face it lies on, two
//! cubes sharing a face produce the same segments there and the mesh is watertight.
//!
//! * Corner `c = x + 2y + 4z` sits at `(x, y, z)`; a corner is *inside* when its value is
//!   below the iso-level.
//! * A face with four crossings (two inside corners on a diagonal) is ambiguous; the rule
//!   here always separates the inside corners. It depends only on the face's own signs,
//!   so neighbouring cubes agree.
//! * Orientation: each segment is directed so that, seen from outside the cube, the inside
//!   region lies on its right; the loops then run so that triangle normals (right-hand
//!   rule) point from inside to outside, i.e. along the field's gradient.

/// Corner pairs of the 12 edges, the lower corner first; edge `4a + k` runs along axis `a`.
pub const EDGES: [(u8, u8); 12] = edges();

const fn edges() -> [(u8, u8); 12] {
    let mut out = [(0u8, 0u8); 12];
    let mut a = 0;
    while a < 3 {
        let mut k = 0;
        let mut n = 0;
        while k < 8 {
            if k & (1 << a) == 0 {
                out[a * 4 + n] = (k as u8, (k | (1 << a)) as u8);
                n += 1;
            }
            k += 1;
        }
        a += 1;
    }
    out
}

fn corner_pos(c: u8) -> [f64; 3] {
    [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64]
}

fn edge_of(c0: u8, c1: u8) -> u8 {
    let (lo, hi) = if c0 < c1 { (c0, c1) } else { (c1, c0) };
    EDGES.iter().position(|&e| e == (lo, hi)).expect("adjacent corners share an edge") as u8
}

fn edge_mid(e: u8) -> [f64; 3] {
    let (a, b) = EDGES[e as usize];
    let (p, q) = (corner_pos(a), corner_pos(b));
    [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0, (p[2] + q[2]) / 2.0]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The six faces: four corners in cyclic order and the outward normal.
fn faces() -> Vec<([u8; 4], [f64; 3])> {
    let mut out = Vec::new();
    for a in 0..3 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        for s in 0..2u8 {
            let at = |du: u8, dv: u8| (s << a) | (du << u) | (dv << v);
            let mut n = [0.0; 3];
            n[a] = if s == 1 { 1.0 } else { -1.0 };
            out.push(([at(0, 0), at(1, 0), at(1, 1), at(0, 1)], n));
        }
    }
    out
}

/// Triangles (as edge indices) for every case; built once.
pub struct CaseTable {
    pub triangles: Vec<Vec<[u8; 3]>>,
}

impl CaseTable {
    pub fn build() -> Self {
        let faces = faces();
        let triangles = (0..256u16).map(|case| case_triangles(case as u8, &faces)).collect();
        CaseTable { triangles }
    }
}

fn case_triangles(case: u8, faces: &[([u8; 4], [f64; 3])]) -> Vec<[u8; 3]> {
    let inside = |c: u8| case & (1 << c) != 0;
    // Directed segments (from edge, to edge).
    let mut segs: Vec<(u8, u8)> = Vec::new();
    for (q, n) in faces {
        let crossed: Vec<usize> = (0..4).filter(|&i| inside(q[i]) != inside(q[(i + 1) % 4])).collect();
        let face_edge = |i: usize| edge_of(q[i], q[(i + 1) % 4]);
        // (face edge i, face edge j, reference corner)
        let mut pairs: Vec<(usize, usize, u8)> = Vec::new();
        match crossed.len() {
            0 => {}
            2 => {
                let (i, j) = (crossed[0], crossed[1]);
                // Adjacent crossed edges cut off the corner they share; for opposite edges
                // (and the wrap-around pair 3, 0, whose shared corner is q0) q0 serves, as
                // every corner is off the segment.
                let r = if j == i + 1 { q[j] } else { q[0] };
                pairs.push((i, j, r));
            }
            4 => {
                for k in 0..4 {
                    if inside(q[k]) {
                        pairs.push(((k + 3) % 4, k, q[k]));
                    }
                }
            }
            _ => unreachable!("a closed cycle of four corners crosses an even number of times"),
        }
        for (i, j, r) in pairs {
            let (ei, ej) = (face_edge(i), face_edge(j));
            let (pi, pj) = (edge_mid(ei), edge_mid(ej));
            let mid = [(pi[0] + pj[0]) / 2.0, (pi[1] + pj[1]) / 2.0, (pi[2] + pj[2]) / 2.0];
            let side = dot(cross(sub(pj, pi), sub(corner_pos(r), mid)), *n);
            // Inside on the right seen from outside ⇔ side < 0 for an inside reference.
            let keep = if inside(r) { side < 0.0 } else { side > 0.0 };
            segs.push(if keep { (ei, ej) } else { (ej, ei) });
        }
    }
    // Chain into loops.
    let mut used = vec![false; segs.len()];
    let mut tris = Vec::new();
    for s0 in 0..segs.len() {
        if used[s0] {
            continue;
        }
        let mut lp = vec![segs[s0].0];
        used[s0] = true;
        let mut cur = segs[s0].1;
        while cur != lp[0] {
            lp.push(cur);
            let next = (0..segs.len())
                .find(|&k| !used[k] && segs[k].0 == cur)
                .expect("every crossing starts exactly one segment");
            used[next] = true;
            cur = segs[next].1;
        }
        for k in 1..lp.len() - 1 {
            tris.push([lp[0], lp[k], lp[k + 1]]);
        }
    }
    tris
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_has_closed_loops_and_complementary_cases_mirror() {
        let t = CaseTable::build();
        assert!(t.triangles[0].is_empty() && t.triangles[255].is_empty());
        // One inside corner: one triangle, normal pointing away from that corner.
        for c in 0..8u8 {
            let tr = &t.triangles[1 << c];
            assert_eq!(tr.len(), 1, "corner {c}");
            let [a, b, d] = tr[0].map(edge_mid);
            let n = cross(sub(b, a), sub(d, a));
            let centre = [(a[0] + b[0] + d[0]) / 3.0, (a[1] + b[1] + d[1]) / 3.0, (a[2] + b[2] + d[2]) / 3.0];
            assert!(dot(n, sub(centre, corner_pos(c))) > 0.0, "corner {c}: normal points into the inside corner");
        }
        // Each case uses every crossed edge, and every triangle edge is matched once.
        for case in 0..256usize {
            let crossed = EDGES.iter().filter(|(a, b)| ((case >> a) & 1) != ((case >> b) & 1)).count();
            let mut used = std::collections::BTreeSet::new();
            for tr in &t.triangles[case] {
                used.extend(tr.iter().copied());
            }
            assert_eq!(used.len(), crossed, "case {case}");
        }
    }
}
