//! Quadric edge-collapse simplification (Garland and Heckbert 1997), for meshes exported
//! to a face budget: flat regions lose their triangles first and edges and corners keep
//! their place, which the preview's vertex clustering ([`crate::simplify`]) does not do.
//!
//! Each vertex carries the sum of the squared-distance quadrics of its faces' planes
//! (weighted by area) and, along open borders, of planes perpendicular to them, so the
//! border of a cropped mesh stays where it is. Edges are collapsed cheapest first (a heap
//! with stale entries skipped), each to the point that minimises the summed quadric (or
//! the better end or the midpoint where that point is ill-defined); a collapse that would
//! flip a face is refused. Colours follow the kept vertex, labels their faces.

use geom::TriMesh;
use glam::{DMat3, DVec3};
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// A symmetric 4×4 quadric `[A b; bᵀ c]`: the error of point x is xᵀAx + 2bᵀx + c.
#[derive(Clone, Copy, Default)]
struct Quadric {
    a: [f64; 6],
    b: [f64; 3],
    c: f64,
}

impl Quadric {
    /// The squared distance to the plane n·x + d = 0 (unit n), times `w`.
    fn plane(n: DVec3, d: f64, w: f64) -> Self {
        Quadric {
            a: [n.x * n.x, n.x * n.y, n.x * n.z, n.y * n.y, n.y * n.z, n.z * n.z].map(|v| v * w),
            b: [n.x * d * w, n.y * d * w, n.z * d * w],
            c: d * d * w,
        }
    }

    fn add(&mut self, o: &Quadric) {
        for i in 0..6 {
            self.a[i] += o.a[i];
        }
        for i in 0..3 {
            self.b[i] += o.b[i];
        }
        self.c += o.c;
    }

    fn matrix(&self) -> DMat3 {
        let a = self.a;
        DMat3::from_cols(DVec3::new(a[0], a[1], a[2]), DVec3::new(a[1], a[3], a[4]), DVec3::new(a[2], a[4], a[5]))
    }

    fn error(&self, x: DVec3) -> f64 {
        let b = DVec3::from(self.b);
        (x.dot(self.matrix() * x) + 2.0 * b.dot(x) + self.c).max(0.0)
    }

    /// The point of least error, or `None` when the quadric is near singular (a plane or a
    /// line of equal error).
    fn minimum(&self) -> Option<DVec3> {
        let m = self.matrix();
        let scale = m.x_axis.length() + m.y_axis.length() + m.z_axis.length();
        if !(m.determinant().abs() > 1e-9 * scale.powi(3)) {
            return None;
        }
        Some(-(m.inverse() * DVec3::from(self.b)))
    }
}

#[derive(PartialEq)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    /// The vertices' collapse counts when the candidate was made: stale when either moved.
    stamp: (u32, u32),
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        other.cost.total_cmp(&self.cost)
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// `mesh` simplified by edge collapses until it has at most `max_faces` faces, or no
/// collapse is left that keeps every face's orientation. Unused vertices are dropped.
pub fn simplify(mesh: &TriMesh, max_faces: usize) -> TriMesh {
    if mesh.faces.len() <= max_faces {
        return mesh.clone();
    }
    let mut pos: Vec<DVec3> = mesh.vertices.iter().map(|v| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect();
    let mut faces: Vec<[u32; 3]> = mesh.faces.clone();
    let mut alive = vec![true; faces.len()];
    let mut around: Vec<Vec<u32>> = vec![Vec::new(); pos.len()];
    for (f, tri) in faces.iter().enumerate() {
        for &v in tri {
            around[v as usize].push(f as u32);
        }
    }
    let mut q = initial_quadrics(&pos, &faces);
    let mut stamp = vec![0u32; pos.len()];
    let mut heap = BinaryHeap::new();
    let push = |heap: &mut BinaryHeap<Candidate>, q: &[Quadric], pos: &[DVec3], stamp: &[u32], u: u32, v: u32| {
        let (_, cost) = best_point(q, pos, u, v);
        heap.push(Candidate { cost, u, v, stamp: (stamp[u as usize], stamp[v as usize]) });
    };
    for tri in &faces {
        for k in 0..3 {
            let (u, v) = (tri[k], tri[(k + 1) % 3]);
            if u < v {
                push(&mut heap, &q, &pos, &stamp, u, v);
            }
        }
    }
    let mut count = faces.len();
    while count > max_faces {
        let Some(c) = heap.pop() else { break };
        let (u, v) = (c.u as usize, c.v as usize);
        if c.stamp != (stamp[u], stamp[v]) {
            continue;
        }
        let (target, _) = best_point(&q, &pos, c.u, c.v);
        if flips(&faces, &alive, &around, &pos, c.u, c.v, target)
            || flips(&faces, &alive, &around, &pos, c.v, c.u, target)
        {
            continue;
        }
        // v goes into u: faces with both die, the others of v now use u.
        let v_faces = std::mem::take(&mut around[v]);
        for f in v_faces {
            let fi = f as usize;
            if !alive[fi] {
                continue;
            }
            if faces[fi].contains(&c.u) {
                alive[fi] = false;
                count -= 1;
            } else {
                for corner in faces[fi].iter_mut() {
                    if *corner == c.v {
                        *corner = c.u;
                    }
                }
                around[u].push(f);
            }
        }
        around[u].retain(|&f| alive[f as usize]);
        pos[u] = target;
        let qv = q[v];
        q[u].add(&qv);
        stamp[u] += 1;
        stamp[v] += 1;
        let mut neighbours: Vec<u32> =
            around[u].iter().flat_map(|&f| faces[f as usize]).filter(|&w| w != c.u).collect();
        neighbours.sort_unstable();
        neighbours.dedup();
        // Every edge of u (and of v) is stale now; u's are made again from its new quadric.
        for w in neighbours {
            let (a, b) = if c.u < w { (c.u, w) } else { (w, c.u) };
            push(&mut heap, &q, &pos, &stamp, a, b);
        }
    }
    let mut out = mesh.clone();
    out.vertices = pos.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    out.faces = faces;
    // Normals of moved vertices no longer hold.
    out.normals = None;
    out.keep_faces(&alive)
}

/// Each vertex's quadric: its faces' planes weighted by area, and along open borders a
/// plane through the border edge perpendicular to its face, weighted heavily so that the
/// border keeps its place.
fn initial_quadrics(pos: &[DVec3], faces: &[[u32; 3]]) -> Vec<Quadric> {
    const BORDER_WEIGHT: f64 = 1000.0;
    let mut q = vec![Quadric::default(); pos.len()];
    let mut edge_faces: HashMap<(u32, u32), u32> = HashMap::new();
    for tri in faces {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            *edge_faces.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    for tri in faces {
        let [a, b, c] = tri.map(|i| pos[i as usize]);
        let cross = (b - a).cross(c - a);
        let area2 = cross.length();
        if !(area2 > 0.0) {
            continue;
        }
        let n = cross / area2;
        let plane = Quadric::plane(n, -n.dot(a), 0.5 * area2);
        for &v in tri {
            q[v as usize].add(&plane);
        }
        for k in 0..3 {
            let (i, j) = (tri[k], tri[(k + 1) % 3]);
            if edge_faces[&(i.min(j), i.max(j))] != 1 {
                continue;
            }
            let (p, r) = (pos[i as usize], pos[j as usize]);
            let edge = r - p;
            let side = edge.cross(n).normalize_or_zero();
            if side == DVec3::ZERO {
                continue;
            }
            let border = Quadric::plane(side, -side.dot(p), BORDER_WEIGHT * edge.length_squared());
            q[i as usize].add(&border);
            q[j as usize].add(&border);
        }
    }
    q
}

/// Where the collapse of edge (u, v) puts the kept vertex, and its error.
fn best_point(q: &[Quadric], pos: &[DVec3], u: u32, v: u32) -> (DVec3, f64) {
    let mut sum = q[u as usize];
    sum.add(&q[v as usize]);
    let (pu, pv) = (pos[u as usize], pos[v as usize]);
    let mut options = vec![pu, pv, 0.5 * (pu + pv)];
    if let Some(m) = sum.minimum() {
        // A minimum far from the edge is the quadric's, not the surface's: keep it near.
        if (m - 0.5 * (pu + pv)).length() <= 2.0 * (pu - pv).length() {
            options.push(m);
        }
    }
    options.into_iter().map(|p| (p, sum.error(p))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or((pu, 0.0))
}

/// Whether moving `moved` to `target` (with `other` merged into it) turns any of its
/// remaining faces over or makes it degenerate.
fn flips(
    faces: &[[u32; 3]],
    alive: &[bool],
    around: &[Vec<u32>],
    pos: &[DVec3],
    moved: u32,
    other: u32,
    target: DVec3,
) -> bool {
    around[moved as usize].iter().any(|&f| {
        let tri = faces[f as usize];
        if !alive[f as usize] || tri.contains(&other) {
            return false;
        }
        let p = tri.map(|i| if i == moved { target } else { pos[i as usize] });
        let before = tri.map(|i| pos[i as usize]);
        let n0 = (before[1] - before[0]).cross(before[2] - before[0]);
        let n1 = (p[1] - p[0]).cross(p[2] - p[0]);
        n1.length_squared() <= 1e-30 * n0.length_squared().max(1e-300) || n0.dot(n1) <= 0.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit sphere by subdividing an octahedron.
    fn sphere(levels: usize) -> TriMesh {
        let mut v: Vec<DVec3> = vec![DVec3::X, DVec3::NEG_X, DVec3::Y, DVec3::NEG_Y, DVec3::Z, DVec3::NEG_Z];
        let mut f: Vec<[u32; 3]> =
            vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
        for _ in 0..levels {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut next = Vec::new();
            let mut midpoint = |a: u32, b: u32, v: &mut Vec<DVec3>| -> u32 {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push((0.5 * (v[a as usize] + v[b as usize])).normalize());
                    v.len() as u32 - 1
                })
            };
            for [a, b, c] in f {
                let (ab, bc, ca) = (midpoint(a, b, &mut v), midpoint(b, c, &mut v), midpoint(c, a, &mut v));
                next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            f = next;
        }
        TriMesh {
            vertices: v.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
            faces: f,
            ..Default::default()
        }
    }

    /// A flat grid of n × n squares in the z = 0 plane, with an open border.
    fn grid(n: u32) -> TriMesh {
        let mut m = TriMesh::default();
        for j in 0..=n {
            for i in 0..=n {
                m.vertices.push([i as f32 / n as f32, j as f32 / n as f32, 0.0]);
            }
        }
        let at = |i: u32, j: u32| j * (n + 1) + i;
        for j in 0..n {
            for i in 0..n {
                m.faces.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                m.faces.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        m
    }

    fn max_radius_error(m: &TriMesh) -> f64 {
        // The faces' centroids: how far inside the sphere the flattened surface lies.
        m.faces
            .iter()
            .map(|f| {
                let c = f.iter().map(|&i| m.vertex(i)).sum::<DVec3>() / 3.0;
                (1.0 - c.length()).abs()
            })
            .fold(0.0, f64::max)
    }

    /// At the same face budget, the quadric collapse stays closer to the sphere than
    /// vertex clustering, and keeps it closed and consistently oriented.
    #[test]
    fn a_sphere_keeps_its_shape_better_than_by_clustering() {
        let fine = sphere(5);
        let budget = fine.faces.len() / 20;
        let q = simplify(&fine, budget);
        let c = crate::simplify::to_face_budget(&fine, budget);
        assert!(q.faces.len() <= budget && q.faces.len() > budget / 2, "{} faces", q.faces.len());
        assert_eq!(crate::open_or_misoriented_edges(&q), 0);
        let (eq, ec) = (max_radius_error(&q), max_radius_error(&c));
        assert!(eq < ec, "quadric {eq:.4}, clustering {ec:.4}");
        assert!(q
            .vertices
            .iter()
            .all(|v| ((DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)).length() - 1.0).abs() < 0.05));
    }

    /// A flat square goes down to a handful of faces, all still in its plane and covering
    /// it to its border.
    #[test]
    fn a_flat_grid_collapses_to_few_faces_in_place() {
        let m = grid(16);
        let s = simplify(&m, 8);
        assert!(s.faces.len() <= 8, "{} faces", s.faces.len());
        assert!(s.vertices.iter().all(|v| v[2].abs() < 1e-6));
        assert!((s.area() - 1.0).abs() < 1e-3, "area {}", s.area());
        let b = s.bounds();
        assert!((b.min - DVec3::ZERO).length() < 1e-3 && (b.max - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-3);
    }

    #[test]
    fn colours_and_labels_follow_and_small_meshes_stay() {
        let mut m = grid(4);
        m.colors = Some(vec![[10, 20, 30]; m.vertices.len()]);
        m.face_labels = Some(vec![geom::label::FLOOR; m.faces.len()]);
        let s = simplify(&m, 10);
        assert_eq!(s.colors.as_ref().unwrap().len(), s.vertices.len());
        assert!(s.face_labels.as_ref().unwrap().iter().all(|&l| l == geom::label::FLOOR));
        assert_eq!(simplify(&m, 1000), m);
    }
}
