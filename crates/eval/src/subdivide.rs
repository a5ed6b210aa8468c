//! Subdivision of a triangle mesh until every edge is at most a given length.
//!
//! Each round splits every edge longer than the limit at its midpoint and re-triangulates
//! each face by how many of its edges were split (one split: two triangles; two: a corner
//! triangle and a quad cut along its shorter diagonal; three: the usual four). A midpoint
//! is shared by both faces of its edge, so a closed mesh stays closed (no T-junctions, which
//! would leak rays in the occlusion test). Rounds repeat until no edge is too long.
//!
//! GO-Surf calls `trimesh.remesh.subdivide_to_size(max_edge=0.015, max_iter=10)`, which
//! instead splits a face into four whenever any of its edges is too long and leaves cracks
//! between faces subdivided in different rounds. Both end with every edge at or below the
//! limit, which is what the culling that follows needs (it keeps or drops whole faces by
//! their corners); ours makes fewer, better-shaped triangles. Face labels are copied to
//! every child face; vertex normals and colours, when present, are averaged at midpoints.

use crate::EvalError;
use geom::TriMesh;
use rayon::prelude::*;

/// Rounds after which subdivision stops even if long edges remain (each round at least
/// halves the longest edge of a face, so 64 rounds reach any finite limit).
const MAX_ROUNDS: usize = 64;

/// Subdivides `mesh` until no edge is longer than `max_edge` (in the mesh's units).
/// Fails when the result would have more than `max_faces` faces (a mesh much larger than
/// the region of interest: cull it to the scene's bounds first). The mesh must be valid.
pub fn subdivide_to_size(mesh: &TriMesh, max_edge: f64, max_faces: usize) -> Result<TriMesh, EvalError> {
    if max_edge.is_nan() || max_edge <= 0.0 {
        return Err(EvalError::InvalidParameter {
            name: "max_edge",
            msg: format!("must be a positive length, got {max_edge}"),
        });
    }
    let mut out = mesh.clone();
    for _ in 0..MAX_ROUNDS {
        if !split_long_edges(&mut out, max_edge, max_faces)? {
            break;
        }
    }
    Ok(out)
}

fn edge_key(a: u32, b: u32) -> u64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    ((lo as u64) << 32) | hi as u64
}

fn dist2(m: &TriMesh, a: u32, b: u32) -> f64 {
    m.vertex(a).distance_squared(m.vertex(b))
}

/// One round; returns false when no edge was too long.
fn split_long_edges(m: &mut TriMesh, max_edge: f64, max_faces: usize) -> Result<bool, EvalError> {
    let limit2 = max_edge * max_edge;
    let masks: Vec<u8> = m
        .faces
        .par_iter()
        .map(|f| {
            let mut mask = 0u8;
            for k in 0..3 {
                if dist2(m, f[k], f[(k + 1) % 3]) > limit2 {
                    mask |= 1 << k;
                }
            }
            mask
        })
        .collect();
    let children: usize = masks.par_iter().map(|&k| 1 + k.count_ones() as usize).sum();
    if children == m.faces.len() {
        return Ok(false);
    }
    if children > max_faces {
        return Err(EvalError::TooLarge {
            what: format!(
                "subdividing to a maximum edge of {max_edge} would make more than {max_faces} faces ({children} after this round)"
            ),
            fix: "pass the scene's bounds so faces far outside them are dropped first, or check the mesh's units".into(),
        });
    }
    let mut keys: Vec<u64> = m
        .faces
        .par_iter()
        .zip(masks.par_iter())
        .flat_map_iter(|(f, &mask)| {
            (0..3).filter(move |k| mask & (1 << k) != 0).map(move |k| edge_key(f[k], f[(k + 1) % 3]))
        })
        .collect();
    keys.par_sort_unstable();
    keys.dedup();
    let nv = m.vertices.len();
    if nv + keys.len() > u32::MAX as usize {
        return Err(EvalError::TooLarge {
            what: format!("subdivision would make more than {} vertices", u32::MAX),
            fix: "pass the scene's bounds so faces far outside them are dropped first".into(),
        });
    }
    let ends = |k: u64| ((k >> 32) as usize, (k & 0xFFFF_FFFF) as usize);
    let mids: Vec<[f32; 3]> = keys
        .par_iter()
        .map(|&k| {
            let (a, b) = ends(k);
            let (a, b) = (m.vertices[a], m.vertices[b]);
            [0, 1, 2].map(|i| (0.5 * (a[i] as f64 + b[i] as f64)) as f32)
        })
        .collect();
    if let Some(normals) = m.normals.as_mut() {
        let extra: Vec<[f32; 3]> = keys
            .par_iter()
            .map(|&k| {
                let (a, b) = ends(k);
                let s = [0, 1, 2].map(|i| normals[a][i] + normals[b][i]);
                let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                if l > 0.0 {
                    s.map(|c| c / l)
                } else {
                    normals[a]
                }
            })
            .collect();
        normals.extend(extra);
    }
    if let Some(colors) = m.colors.as_mut() {
        let extra: Vec<[u8; 3]> = keys
            .par_iter()
            .map(|&k| {
                let (a, b) = ends(k);
                [0, 1, 2].map(|i| (colors[a][i] as u16 + colors[b][i] as u16).div_ceil(2) as u8)
            })
            .collect();
        colors.extend(extra);
    }
    m.vertices.extend(mids);

    let vertices = &m.vertices;
    let mid = |a: u32, b: u32| -> u32 {
        // Every long edge was collected above, so the search always succeeds.
        match keys.binary_search(&edge_key(a, b)) {
            Ok(i) => (nv + i) as u32,
            Err(_) => unreachable!("edge missing from the split list"),
        }
    };
    let d2 = |a: u32, b: u32| {
        let (p, q) = (vertices[a as usize], vertices[b as usize]);
        (0..3).map(|i| (p[i] as f64 - q[i] as f64).powi(2)).sum::<f64>()
    };
    let labels = m.face_labels.as_deref();
    let split: Vec<([u32; 3], u8)> = m
        .faces
        .par_iter()
        .zip(masks.par_iter())
        .enumerate()
        .flat_map_iter(|(fi, (f, &mask))| {
            let label = labels.map_or(0, |l| l[fi]);
            let mut tris: Vec<[u32; 3]> = Vec::with_capacity(4);
            match mask.count_ones() {
                0 => tris.push(*f),
                1 => {
                    let k = mask.trailing_zeros() as usize;
                    let (a, b, c) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
                    let mab = mid(a, b);
                    tris.push([a, mab, c]);
                    tris.push([mab, b, c]);
                }
                2 => {
                    // Edge k = (a, b) is the one left whole.
                    let k = (!mask & 7).trailing_zeros() as usize;
                    let (a, b, c) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
                    let (mbc, mca) = (mid(b, c), mid(c, a));
                    tris.push([mbc, c, mca]);
                    if d2(a, mbc) <= d2(b, mca) {
                        tris.push([a, b, mbc]);
                        tris.push([a, mbc, mca]);
                    } else {
                        tris.push([a, b, mca]);
                        tris.push([b, mbc, mca]);
                    }
                }
                _ => {
                    let (a, b, c) = (f[0], f[1], f[2]);
                    let (mab, mbc, mca) = (mid(a, b), mid(b, c), mid(c, a));
                    tris.push([a, mab, mca]);
                    tris.push([mab, b, mbc]);
                    tris.push([mca, mbc, c]);
                    tris.push([mab, mbc, mca]);
                }
            }
            tris.into_iter().map(move |t| (t, label))
        })
        .collect();
    let (faces, new_labels): (Vec<[u32; 3]>, Vec<u8>) = split.into_iter().unzip();
    m.faces = faces;
    if m.face_labels.is_some() {
        m.face_labels = Some(new_labels);
    }
    Ok(true)
}

/// The longest edge of a mesh (0 for a mesh without faces).
pub fn max_edge_length(mesh: &TriMesh) -> f64 {
    mesh.faces
        .par_iter()
        .map(|f| (0..3).map(|k| dist2(mesh, f[k], f[(k + 1) % 3])).fold(0.0f64, f64::max))
        .reduce(|| 0.0, f64::max)
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// An axis-aligned unit cube, two triangles per side, outward normals, labelled by side.
    fn cube() -> TriMesh {
        let v = (0..8).map(|i| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32]).collect();
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let mut faces = Vec::new();
        let mut labels = Vec::new();
        for (i, q) in quads.iter().enumerate() {
            faces.push([q[0], q[1], q[2]]);
            faces.push([q[0], q[2], q[3]]);
            labels.extend([i as u8, i as u8]);
        }
        TriMesh { vertices: v, faces, face_labels: Some(labels), ..Default::default() }
    }

    #[test]
    fn edges_end_below_the_limit_and_area_is_kept() {
        let m = cube();
        let s = subdivide_to_size(&m, 0.1, 1 << 24).unwrap();
        assert!(max_edge_length(&s) <= 0.1);
        assert!((s.area() - 6.0).abs() < 1e-5);
        assert!((s.signed_volume() - 1.0).abs() < 1e-5, "orientation kept");
        // Label areas are kept side by side.
        let labels = s.face_labels.as_ref().unwrap();
        for side in 0..6u8 {
            let a: f64 = (0..s.faces.len()).filter(|&f| labels[f] == side).map(|f| s.face_area(f)).sum();
            assert!((a - 1.0).abs() < 1e-5, "side {side}: {a}");
        }
    }

    #[test]
    fn result_is_watertight() {
        // Every undirected edge of a closed subdivided mesh is shared by exactly two faces.
        let s = subdivide_to_size(&cube(), 0.07, 1 << 24).unwrap();
        let mut count: HashMap<u64, u32> = HashMap::new();
        for f in &s.faces {
            for k in 0..3 {
                *count.entry(edge_key(f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        assert!(count.values().all(|&c| c == 2));
    }

    #[test]
    fn short_meshes_are_unchanged_and_limits_hold() {
        let m = cube();
        assert_eq!(subdivide_to_size(&m, 2.0, 100).unwrap(), m);
        assert!(matches!(subdivide_to_size(&m, 0.001, 10_000), Err(EvalError::TooLarge { .. })));
        assert!(subdivide_to_size(&m, 0.0, 10).is_err());
    }
}
