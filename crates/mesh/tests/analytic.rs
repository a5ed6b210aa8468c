//! Marching cubes on analytic signed distance functions at 128³: area and enclosed volume
//! against the exact values, watertightness, orientation, and independence of the block size.

use mesh::{extract, open_or_misoriented_edges, remove_small_components, Grid, Options};
use std::f64::consts::PI;

fn sphere(p: [f32; 3]) -> f32 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.7
}

// Marching cubes bevels a sharp edge, losing ~0.4 cell widths of area per unit of edge
// length (measured: 1.3 % on a box of half-extents 0.61 × 0.47 × 0.33 at 128³); a box that
// fills the grid keeps that O(h) deficit below 1 %.
const BOX: [f32; 3] = [0.83, 0.74, 0.66];

fn boxed(p: [f32; 3]) -> f32 {
    let q = [p[0].abs() - BOX[0], p[1].abs() - BOX[1], p[2].abs() - BOX[2]];
    let outside = (q[0].max(0.0).powi(2) + q[1].max(0.0).powi(2) + q[2].max(0.0).powi(2)).sqrt();
    outside + q[0].max(q[1]).max(q[2]).min(0.0)
}

const TORUS: (f32, f32) = (0.55, 0.22);

fn torus(p: [f32; 3]) -> f32 {
    let ring = (p[0] * p[0] + p[1] * p[1]).sqrt() - TORUS.0;
    (ring * ring + p[2] * p[2]).sqrt() - TORUS.1
}

fn run(f: fn([f32; 3]) -> f32, block: usize) -> geom::TriMesh {
    // An offset box so that no surface lines up with the grid planes.
    let grid = Grid { min: [-1.013; 3], max: [0.991, 1.007, 0.987], res: [128; 3] };
    extract(&grid, Options { block, iso: 0.0 }, |p, v| {
        for (o, q) in v.iter_mut().zip(p) {
            *o = f(*q);
        }
    })
    .unwrap()
}

fn check(name: &str, f: fn([f32; 3]) -> f32, area: f64, volume: f64) {
    let m = run(f, 64);
    let (a, v) = (m.area(), m.signed_volume());
    println!("{name}: {} faces, area {a:.5} (exact {area:.5}), volume {v:.5} (exact {volume:.5})", m.faces.len());
    assert!((a / area - 1.0).abs() < 0.01, "{name}: area {a} vs {area}");
    assert!(
        (v / volume - 1.0).abs() < 0.01,
        "{name}: volume {v} vs {volume} (a negative volume means inverted normals)"
    );
    assert_eq!(open_or_misoriented_edges(&m), 0, "{name}: open or inconsistently oriented edges");
    for block in [7, 16, 128] {
        let other = run(f, block);
        assert_eq!(other.vertices, m.vertices, "{name}: vertices differ with block {block}");
        assert_eq!(other.faces, m.faces, "{name}: faces differ with block {block}");
    }
}

#[test]
fn sphere_area_volume_and_closure() {
    let r = 0.7f64;
    check("sphere", sphere, 4.0 * PI * r * r, 4.0 / 3.0 * PI * r * r * r);
}

#[test]
fn box_area_volume_and_closure() {
    let [a, b, c] = BOX.map(|x| 2.0 * x as f64);
    check("box", boxed, 2.0 * (a * b + b * c + c * a), a * b * c);
}

#[test]
fn torus_area_volume_and_closure() {
    let (big, small) = (TORUS.0 as f64, TORUS.1 as f64);
    check("torus", torus, 4.0 * PI * PI * big * small, 2.0 * PI * PI * big * small * small);
}

#[test]
fn inverted_field_flips_orientation_and_small_pieces_go() {
    // Two spheres, one tiny: clean-up keeps the big one.
    let two = |p: [f32; 3]| {
        let a = sphere(p);
        let q = [p[0] - 0.85, p[1] - 0.85, p[2] - 0.85];
        let b = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() - 0.08;
        a.min(b)
    };
    let grid = Grid::over([-1.0; 3], [1.0; 3], 96);
    let m = extract(&grid, Options::default(), |p, v| v.iter_mut().zip(p).for_each(|(o, q)| *o = two(*q))).unwrap();
    let (clean, removed) = remove_small_components(&m, 0.05);
    assert_eq!(removed, 1);
    assert!(clean.faces.len() < m.faces.len() && clean.faces.len() > m.faces.len() / 2);
    assert_eq!(open_or_misoriented_edges(&clean), 0);
    // A room-like field (positive inside, negative outside) gives inward normals.
    let inv =
        extract(&grid, Options::default(), |p, v| v.iter_mut().zip(p).for_each(|(o, q)| *o = -sphere(*q))).unwrap();
    assert!(inv.signed_volume() < 0.0);
}

#[test]
fn bad_grids_and_broken_fields_are_errors() {
    let g = Grid { min: [0.0; 3], max: [1.0; 3], res: [1, 4, 4] };
    assert!(extract(&g, Options::default(), |_, _| {}).is_err());
    let g = Grid { min: [0.0; 3], max: [1.0; 3], res: [8; 3] };
    let e = extract(&g, Options::default(), |_, v| v.fill(f32::NAN)).unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
    assert!(extract(&g, Options { block: 0, iso: 0.0 }, |_, _| {}).is_err());
}

#[test]
fn clustering_meets_a_face_budget_and_keeps_the_shape() {
    let mut m = run(sphere, 64);
    m.colors = Some(m.vertices.iter().map(|v| if v[0] > 0.0 { [200, 10, 10] } else { [10, 10, 200] }).collect());
    let full = m.faces.len();
    let small = mesh::simplify::to_face_budget(&m, full / 10);
    let r = 0.7f64;
    let (a, v) = (small.area(), small.signed_volume());
    println!("{full} → {} faces, area {a:.4}, volume {v:.4}", small.faces.len());
    assert!(small.faces.len() <= full / 10 && small.faces.len() > full / 40, "{} faces", small.faces.len());
    assert!((a / (4.0 * PI * r * r) - 1.0).abs() < 0.03, "area {a}");
    assert!((v / (4.0 / 3.0 * PI * r.powi(3)) - 1.0).abs() < 0.03, "volume {v} (negative: flipped)");
    let cols = small.colors.as_ref().unwrap();
    assert_eq!(cols.len(), small.vertices.len());
    // Colours follow positions: far from the seam they are the side's colour.
    for (p, c) in small.vertices.iter().zip(cols) {
        if p[0] > 0.1 {
            assert_eq!(*c, [200, 10, 10]);
        }
    }
    assert!(small.faces.iter().flatten().all(|&i| (i as usize) < small.vertices.len()));
    // Within budget already: unchanged.
    assert_eq!(mesh::simplify::to_face_budget(&m, full), m);
}

/// The triangle count scales with the square of the resolution, so a coarse pilot
/// extraction predicts a fine one's size (what `nerfprior mesh` checks against the memory
/// budget before it starts).
#[test]
fn a_pilot_extraction_predicts_the_output_size() {
    let at = |n: usize| {
        let grid = Grid::over([-1.013; 3], [0.991, 1.007, 0.987], n);
        extract(&grid, Options::default(), |p, v| v.iter_mut().zip(p).for_each(|(o, q)| *o = torus(*q))).unwrap()
    };
    let pilot = at(mesh::PILOT_RESOLUTION).faces.len();
    let fine = at(160).faces.len() as f64;
    let predicted = mesh::faces_at(160, mesh::PILOT_RESOLUTION, pilot) as f64;
    assert!((predicted / fine - 1.0).abs() < 0.1, "predicted {predicted} faces, extracted {fine}");
    assert_eq!(mesh::output_bytes(1000), Some(1000 * mesh::BYTES_PER_FACE));
    assert_eq!(mesh::output_bytes(u64::MAX), None);
    assert_eq!(mesh::faces_at(usize::MAX, 64, 1000), u64::MAX);
}

/// A grid whose points cannot be numbered is refused at once; it used to list every
/// block first (2^42 of them here: an abort for want of memory).
#[test]
fn a_grid_too_large_to_number_is_refused_before_any_work() {
    let grid = Grid { min: [0.0; 3], max: [1.0; 3], res: [1 << 20; 3] };
    let err = extract(&grid, Options::default(), |_, v| v.fill(1.0)).unwrap_err();
    assert!(err.to_string().contains("more points than marching cubes can number"), "{err}");
}
