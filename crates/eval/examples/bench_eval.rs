//! Times `neural-rgbd` on a room-sized case: a 5 × 4 × 2.6 m room with a table, about
//! 1 M faces in the ground truth and 1 M in a wavy prediction, seen by 20 cameras inside.
//! Also times the k-d tree alone (1 M points against 1 M queries) as the machine's
//! reference figure, since these machines are shared and timings are noisy.
//!
//!     cargo run --release -p nerfprior-eval --example bench_eval

use eval::{evaluate, KdTree, Protocol, View};
use geom::{label, Aabb, Intrinsics, Pose, TriMesh};
use glam::DVec3;
use std::time::Instant;

const ROOM: [f64; 3] = [5.0, 4.0, 2.6];

/// Appends `origin + s·u + t·v` as a grid of cells no larger than `cell`, facing `u × v`,
/// displaced along its normal by `bump(point)`.
fn add_quad(m: &mut TriMesh, origin: DVec3, u: DVec3, v: DVec3, cell: f64, l: u8, bump: &dyn Fn(DVec3) -> f64) {
    let n = u.cross(v).normalize();
    let (nu, nv) = ((u.length() / cell).ceil() as u32, (v.length() / cell).ceil() as u32);
    let base = m.vertices.len() as u32;
    for j in 0..=nv {
        for i in 0..=nu {
            let p = origin + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64);
            m.vertices.push((p + n * bump(p)).as_vec3().to_array());
        }
    }
    let labels = m.face_labels.get_or_insert_with(Vec::new);
    let idx = |i: u32, j: u32| base + j * (nu + 1) + i;
    for j in 0..nv {
        for i in 0..nu {
            m.faces.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            m.faces.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            labels.extend([l, l]);
        }
    }
}

/// Sides of the box `[min, max]` as (origin, u, v) with u × v pointing out of it.
fn box_sides(min: DVec3, max: DVec3) -> [(DVec3, DVec3, DVec3); 6] {
    let d = max - min;
    let (dx, dy, dz) = (DVec3::X * d.x, DVec3::Y * d.y, DVec3::Z * d.z);
    [
        (min, dz, dy),
        (DVec3::new(max.x, min.y, min.z), dy, dz),
        (min, dx, dz),
        (DVec3::new(min.x, max.y, min.z), dz, dx),
        (min, dy, dx),
        (DVec3::new(min.x, min.y, max.z), dx, dy),
    ]
}

fn room(cell: f64, bump: &dyn Fn(DVec3) -> f64) -> TriMesh {
    let mut m = TriMesh::default();
    for (s, (o, u, v)) in box_sides(DVec3::ZERO, DVec3::from_array(ROOM)).into_iter().enumerate() {
        let l = match s {
            4 => label::FLOOR,
            5 => label::CEILING,
            _ => label::WALL,
        };
        // Inward: swap u and v.
        add_quad(&mut m, o, v, u, cell, l, bump);
    }
    for (s, (o, u, v)) in box_sides(DVec3::new(1.0, 1.0, 0.0), DVec3::new(2.6, 1.9, 0.75)).into_iter().enumerate() {
        if s != 4 {
            add_quad(&mut m, o, u, v, cell, label::OBJECT, bump);
        }
    }
    m
}

fn views() -> Vec<View> {
    let k = Intrinsics::pinhole(320.0, 320.0, 320.0, 240.0, 640, 480);
    let c = DVec3::new(ROOM[0] / 2.0, ROOM[1] / 2.0, 0.0);
    (0..20)
        .map(|i| {
            let a = i as f64 / 20.0 * std::f64::consts::TAU;
            let dir = DVec3::new(a.cos(), a.sin(), 0.0);
            let eye = c + dir * 0.8 + DVec3::Z * (1.3 + 0.3 * (i % 3) as f64);
            let target = c + dir * 2.0 + DVec3::Z * [0.2, 1.3, 2.4][i % 3];
            View::new(k, Pose::look_at(eye, target, DVec3::Z).expect("cameras are not degenerate"))
        })
        .collect()
}

fn main() {
    let t = Instant::now();
    let gt = room(0.0133, &|_| 0.0);
    // A prediction with a different tessellation and 5 mm waves along the normals.
    let pred = room(0.0131, &|p| 0.005 * (7.0 * p.x).sin() * (5.0 * p.y + 3.0 * p.z).cos());
    let views = views();
    println!(
        "inputs: ground truth {} faces, prediction {} faces, {} views (built in {:.2?})",
        gt.faces.len(),
        pred.faces.len(),
        views.len(),
        t.elapsed()
    );

    let t = Instant::now();
    let bounds = Aabb::new(DVec3::ZERO, DVec3::from_array(ROOM));
    let protocol: Protocol = "neural-rgbd".parse().expect("a known protocol");
    match evaluate(&pred, &gt, &views, Some(bounds), &protocol, 0) {
        Ok(m) => println!(
            "{m}\nneural-rgbd evaluation: {:.2} s on {} threads",
            t.elapsed().as_secs_f64(),
            rayon::current_num_threads()
        ),
        Err(e) => {
            eprintln!("evaluation failed: {e}");
            std::process::exit(1);
        }
    }

    // Reference: 1 M points against 1 M queries.
    let a = eval::sample::sample_surface(&gt, 1_000_000, 1).points;
    let b = eval::sample::sample_surface(&gt, 1_000_000, 2).points;
    let t = Instant::now();
    let tree = KdTree::build(&a);
    let build = t.elapsed().as_secs_f64();
    let nn = tree.nearest_many(&b);
    let total = t.elapsed().as_secs_f64();
    let mean = nn.iter().map(|n| n.distance as f64).sum::<f64>() / nn.len() as f64;
    println!("reference: k-d tree of 1 M points built in {build:.2} s, 1 M nearest-neighbour queries in {:.2} s (mean distance {mean:.4})", total - build);
}
