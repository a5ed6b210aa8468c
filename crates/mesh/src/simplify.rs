//! Fewer triangles for a preview: vertex clustering on a regular grid.
//!
//! Every vertex falls in a cubic cell; a cell's vertices merge into one at their mean
//! position (and mean colour), faces whose corners merge are dropped, and exact duplicate
//! faces go. It does not preserve topology or sharp features the way quadric
//! simplification does, but it is linear in the mesh size, needs no priority queue, and
//! its error is bounded by the cell size, which is all an interactive preview needs.

use geom::TriMesh;
use std::collections::HashMap;

/// Clusters `mesh`'s vertices in cubic cells of side `cell` (world units).
pub fn cluster(mesh: &TriMesh, cell: f64) -> TriMesh {
    assert!(cell > 0.0, "cell size must be positive");
    let b = mesh.bounds();
    let key = |v: &[f32; 3]| -> [i64; 3] { [0, 1, 2].map(|a| ((v[a] as f64 - b.min[a]) / cell).floor() as i64) };
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut of_vertex = Vec::with_capacity(mesh.vertices.len());
    let mut sum_pos: Vec<[f64; 3]> = Vec::new();
    let mut sum_col: Vec<[f64; 3]> = Vec::new();
    let mut count: Vec<u32> = Vec::new();
    for (i, v) in mesh.vertices.iter().enumerate() {
        let c = *index.entry(key(v)).or_insert_with(|| {
            sum_pos.push([0.0; 3]);
            sum_col.push([0.0; 3]);
            count.push(0);
            (count.len() - 1) as u32
        }) as usize;
        of_vertex.push(c as u32);
        for a in 0..3 {
            sum_pos[c][a] += v[a] as f64;
        }
        if let Some(cols) = &mesh.colors {
            for a in 0..3 {
                sum_col[c][a] += cols[i][a] as f64;
            }
        }
        count[c] += 1;
    }
    let mut seen = std::collections::HashSet::new();
    let mut faces = Vec::new();
    let mut labels = Vec::new();
    for (fi, f) in mesh.faces.iter().enumerate() {
        let g = f.map(|v| of_vertex[v as usize]);
        if g[0] == g[1] || g[1] == g[2] || g[0] == g[2] {
            continue;
        }
        // One rotation per triangle, so the same oriented triangle is recognised.
        let r = (0..3).min_by_key(|&k| g[k]).unwrap_or(0);
        let canon = [g[r], g[(r + 1) % 3], g[(r + 2) % 3]];
        if seen.insert(canon) {
            faces.push(g);
            if let Some(l) = &mesh.face_labels {
                labels.push(l[fi]);
            }
        }
    }
    // Drop clusters no face uses, keeping the clusters' order.
    let mut used = vec![u32::MAX; count.len()];
    let mut order = Vec::new();
    for f in &mut faces {
        for v in f.iter_mut() {
            if used[*v as usize] == u32::MAX {
                used[*v as usize] = order.len() as u32;
                order.push(*v as usize);
            }
            *v = used[*v as usize];
        }
    }
    let mean = |s: [f64; 3], n: u32| s.map(|x| x / n as f64);
    TriMesh {
        vertices: order.iter().map(|&c| mean(sum_pos[c], count[c]).map(|x| x as f32)).collect(),
        faces,
        normals: None,
        colors: mesh.colors.as_ref().map(|_| {
            order.iter().map(|&c| mean(sum_col[c], count[c]).map(|x| x.round().clamp(0.0, 255.0) as u8)).collect()
        }),
        face_labels: mesh.face_labels.as_ref().map(|_| labels),
    }
}

/// The mesh itself when it has at most `max_faces` faces; otherwise [`cluster`] with the
/// finest cell (shrinking by 20 % steps from 1/1024 of the longest side) that brings it
/// under `max_faces`.
pub fn to_face_budget(mesh: &TriMesh, max_faces: usize) -> TriMesh {
    if mesh.faces.len() <= max_faces || mesh.vertices.is_empty() {
        return mesh.clone();
    }
    let e = mesh.bounds().extent();
    let side = e.x.max(e.y).max(e.z).max(f64::MIN_POSITIVE);
    // Faces scale with 1/cell², so start from the cell the budget suggests and grow it.
    let mut cell = side / 1024.0;
    let mut out = cluster(mesh, cell);
    let ratio = out.faces.len() as f64 / max_faces as f64;
    if ratio > 1.0 {
        cell *= ratio.sqrt();
        out = cluster(mesh, cell);
    }
    while out.faces.len() > max_faces {
        cell *= 1.2;
        out = cluster(mesh, cell);
    }
    out
}
