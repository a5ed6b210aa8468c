//! Checks that the synthetic scenes are what they claim: deterministic, with depth and
//! normals exactly those of the ground-truth mesh, cameras in sensible places, labels on
//! every face, and texture where there should be texture and none where there should not.

use super::*;
use geom::{pixel_center_ray, Bvh};

fn small(kind: SceneKindSynth, seed: u64) -> SynthConfig {
    SynthConfig { kind, views: 8, width: 64, height: 48, seed, ..SynthConfig::room() }
}

#[test]
fn deterministic_for_a_seed() {
    for kind in [SceneKindSynth::Room, SceneKindSynth::Object] {
        let a = generate(&small(kind, 3));
        let b = generate(&small(kind, 3));
        assert_eq!(a.poses, b.poses);
        assert_eq!(a.images, b.images);
        assert_eq!(a.depths, b.depths);
        assert_eq!(a.mesh, b.mesh);
        let c = generate(&small(kind, 4));
        assert_ne!(a.images, c.images, "{kind:?}: the seed changes nothing");
        assert_ne!(a.poses, c.poses);
    }
}

/// Depth is z = t·z_scale of the closest hit of the pixel-centre ray on the ground-truth
/// mesh (a BVH built afresh from the mesh, as a consumer of `mesh_gt.ply` would), and the
/// normal is that face's normal in camera axes, facing the camera.
#[test]
fn depth_and_normals_are_those_of_the_mesh() {
    for kind in [SceneKindSynth::Room, SceneKindSynth::Object] {
        let s = generate(&small(kind, 1));
        let bvh = Bvh::build(&s.mesh);
        let k = &s.intrinsics;
        let mut hits = 0;
        for (v, pose) in s.poses.iter().enumerate() {
            for row in 0..k.height {
                for col in 0..k.width {
                    let i = (row * k.width + col) as usize;
                    let ray = pixel_center_ray(k, pose, col, row);
                    let d = s.depths[v][i];
                    match bvh.intersect(&ray, f64::INFINITY) {
                        Some(h) => {
                            hits += 1;
                            let z = (h.t * ray.z_scale) as f32;
                            assert!(
                                (d - z).abs() <= 1e-6 * z.max(1.0),
                                "{kind:?} view {v} pixel ({col},{row}): {d} vs {z}"
                            );
                            assert_eq!(s.face_ids[v][i], h.face);
                            let mut n = s.mesh.face_normal_scaled(h.face as usize).normalize();
                            if n.dot(ray.direction) > 0.0 {
                                n = -n;
                            }
                            let nc = pose.rotation.transpose() * n;
                            let got = s.normals[v][i];
                            let got = DVec3::new(got[0] as f64, got[1] as f64, got[2] as f64);
                            assert!((got - nc).length() < 1e-5, "{got:?} vs {nc:?}");
                            // Facing the camera: the camera ray (z forward) meets it head-on.
                            assert!(got.dot(pose.rotation.transpose() * ray.direction) < 0.0);
                        }
                        None => {
                            assert_eq!(d, 0.0);
                            assert_eq!(s.normals[v][i], [0.0; 3]);
                        }
                    }
                }
            }
        }
        let total = s.poses.len() * (k.width * k.height) as usize;
        match kind {
            // The room is closed: every ray hits.
            SceneKindSynth::Room => assert_eq!(hits, total),
            SceneKindSynth::Object => assert!(hits > total / 2),
        }
    }
}

#[test]
fn room_cameras_are_inside_and_clear_of_furniture() {
    for seed in [0, 1, 2] {
        let lay = layout(&SynthConfig { seed, ..SynthConfig::room() }, None);
        assert_eq!(lay.poses.len(), 80);
        let inner = lay.bounds.padded(-0.5);
        for (i, p) in lay.poses.iter().enumerate() {
            let c = p.center();
            assert!(
                inner.contains(DVec3::new(c.x, c.y, inner.center().z)),
                "view {i} at {c:?} is within 0.5 m of a wall"
            );
            assert!((room::CAMERA_HEIGHT.0..=room::CAMERA_HEIGHT.1).contains(&c.z), "view {i} at height {}", c.z);
            for o in &lay.obstacles {
                assert!(!o.contains(c, 0.1), "view {i} at {c:?} is inside furniture {o:?}");
            }
            for (sc, r) in &lay.spheres {
                assert!((c - *sc).length() > r + 0.1);
            }
            // Upright: no roll (camera x axis horizontal), y pointing down-ish.
            assert!(p.rotation.x_axis.z.abs() < 1e-12);
            assert!(p.rotation.y_axis.z < 0.0);
            assert!((p.rotation.determinant() - 1.0).abs() < 1e-12);
        }
        // Varied yaw: headings cover most of the circle.
        let mut sectors = [false; 8];
        for p in &lay.poses {
            let f = p.forward();
            let a = f.y.atan2(f.x).rem_euclid(std::f64::consts::TAU);
            sectors[(a / std::f64::consts::TAU * 8.0) as usize % 8] = true;
        }
        assert!(sectors.iter().filter(|&&s| s).count() >= 7, "{sectors:?}");
    }
}

#[test]
fn object_cameras_look_at_the_object_from_above() {
    let lay = layout(&SynthConfig::object(), None);
    let center = lay.bounds.center();
    for p in &lay.poses {
        let c = p.center();
        assert!(c.z > 0.5 && !lay.bounds.contains(c));
        let to = (center - c).normalize();
        assert!(p.forward().dot(to) > 0.98);
        assert!(p.rotation.y_axis.z < 0.0);
    }
}

#[test]
fn object_cameras_keep_to_the_elevation_asked_for() {
    // Elevation seen from the point the cameras circle (half the object's height).
    let elevation = |cfg: &SynthConfig| -> Vec<f64> {
        let lay = layout(cfg, None);
        let target = DVec3::new(0.0, 0.0, 0.5 * (lay.bounds.max.z - 0.1));
        lay.poses
            .iter()
            .map(|p| {
                let d = p.center() - target;
                d.z.atan2(d.truncate().length()).to_degrees()
            })
            .collect()
    };
    let low = elevation(&SynthConfig { views: 24, elevation_deg: (5.0, 25.0), ..SynthConfig::object() });
    let default = elevation(&SynthConfig { views: 24, ..SynthConfig::object() });
    // Within the range (up to the jitter of ±0.03 rad ≈ 1.7°), and spread over it.
    assert!(low.iter().all(|e| (3.0..27.0).contains(e)), "{low:?}");
    assert!(low.iter().any(|&e| e < 10.0) && low.iter().any(|&e| e > 20.0), "{low:?}");
    assert!(default.iter().any(|&e| e > 60.0) && default.iter().all(|e| (13.0..72.0).contains(e)), "{default:?}");
}

#[test]
fn every_face_is_labelled() {
    let room = generate(&SynthConfig { views: 0, ..SynthConfig::room() });
    assert!(room.mesh.validate().is_ok());
    let labels = room.mesh.face_labels.as_ref().unwrap();
    assert_eq!(labels.len(), room.mesh.faces.len());
    let counts = room.label_counts();
    assert_eq!(counts.iter().sum::<usize>(), labels.len(), "a label outside wall/floor/ceiling/object");
    assert!(counts.iter().all(|&c| c > 0), "{counts:?}");
    // Structure faces point into the room and lie on its box; label matches the plane.
    let b = room.bounds;
    for (f, &l) in labels.iter().enumerate() {
        let [p0, p1, p2] = room.mesh.triangle(f);
        let c = (p0 + p1 + p2) / 3.0;
        let n = room.mesh.face_normal_scaled(f).normalize();
        match l {
            label::FLOOR => assert!(c.z.abs() < 1e-6 && n.z > 0.999),
            label::CEILING => assert!((c.z - b.max.z).abs() < 1e-6 && n.z < -0.999),
            label::WALL => {
                assert!(n.z.abs() < 1e-9 && n.dot(b.center() - c) > 0.0);
                let on_wall = c.x.abs() < 1e-5
                    || c.y.abs() < 1e-5
                    || (c.x - b.max.x).abs() < 1e-5
                    || (c.y - b.max.y).abs() < 1e-5;
                assert!(on_wall);
            }
            _ => assert!(b.contains(c)),
        }
    }
    // Faces are small enough for vertex-based metrics (≤ 10 cm cells).
    let sphere_faces = counts[label::OBJECT as usize];
    assert!(sphere_faces > 2000);
    let obj = generate(&SynthConfig { views: 0, ..SynthConfig::object() });
    let c = obj.label_counts();
    assert!(
        c[label::FLOOR as usize] > 0
            && c[label::OBJECT as usize] > 2000
            && c[label::WALL as usize] == 0
            && c[label::CEILING as usize] == 0
    );
}

/// Mean absolute difference of luminance (0–255) between horizontally adjacent pixels
/// that both see faces accepted by `class`.
fn neighbour_contrast(s: &SynthScene, class: impl Fn(usize) -> bool) -> (f64, usize) {
    let (w, h) = (s.intrinsics.width as usize, s.intrinsics.height as usize);
    let lum = |img: &Image8, i: usize| {
        0.299 * img.data[3 * i] as f64 + 0.587 * img.data[3 * i + 1] as f64 + 0.114 * img.data[3 * i + 2] as f64
    };
    let (mut sum, mut n) = (0.0, 0);
    for (v, img) in s.images.iter().enumerate() {
        for row in 0..h {
            for col in 0..w - 1 {
                let i = row * w + col;
                let (fa, fb) = (s.face_ids[v][i], s.face_ids[v][i + 1]);
                if fa == u32::MAX || fb == u32::MAX || !class(fa as usize) || !class(fb as usize) {
                    continue;
                }
                sum += (lum(img, i) - lum(img, i + 1)).abs();
                n += 1;
            }
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::NAN }, n)
}

#[test]
fn texture_where_expected_and_none_on_plain_surfaces() {
    let s = generate(&SynthConfig { views: 16, width: 128, height: 96, ..SynthConfig::room() });
    for (v, img) in s.images.iter().enumerate() {
        let mean = img.data.iter().map(|&x| x as f64).sum::<f64>() / img.data.len() as f64;
        let var = img.data.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / img.data.len() as f64;
        assert!(mean > 30.0 && mean < 220.0 && var.sqrt() > 5.0, "view {v}: mean {mean:.1}, std {:.1}", var.sqrt());
        let saturated = img.data.iter().filter(|&&x| x == 255).count() as f64 / img.data.len() as f64;
        assert!(saturated < 0.01, "view {v}: {:.1} % of values clip", 100.0 * saturated);
    }
    let labels = s.mesh.face_labels.clone().unwrap();
    let east = |f: usize| {
        let [a, b, c] = s.mesh.triangle(f);
        labels[f] == label::WALL && [a, b, c].iter().all(|p| (p.x - room::SIZE.x).abs() < 1e-5)
    };
    let (floor, nf) = neighbour_contrast(&s, |f| labels[f] == label::FLOOR);
    let (plain, np) = neighbour_contrast(&s, east);
    let (ceiling, nc) = neighbour_contrast(&s, |f| labels[f] == label::CEILING);
    let (plaster, nw) = neighbour_contrast(&s, |f| labels[f] == label::WALL && !east(f));
    // The cameras look down a little, so the ceiling is seen least.
    assert!(nf > 1000 && np > 1000 && nc > 100 && nw > 1000, "{nf} {np} {nc} {nw}");
    println!(
        "neighbour contrast: floor {floor:.2}, plaster walls {plaster:.2}, plain wall {plain:.2}, ceiling {ceiling:.2}"
    );
    // Only smooth shading (and soft shadow edges) varies on the plain surfaces.
    assert!(plain < 1.0 && ceiling < 1.0, "plain wall {plain:.2}, ceiling {ceiling:.2}");
    assert!(plaster > plain, "plaster {plaster:.2} vs plain {plain:.2}");
    assert!(floor > 5.0 * plain.max(0.2), "floor {floor:.2} vs plain wall {plain:.2}");
}

#[test]
fn object_masks_cover_the_object_only() {
    let s = generate(&small(SceneKindSynth::Object, 0));
    let labels = s.mesh.face_labels.clone().unwrap();
    let (mut fg, mut bg) = (0, 0);
    for v in 0..s.poses.len() {
        for (i, &m) in s.masks[v].iter().enumerate() {
            let f = s.face_ids[v][i];
            let is_obj = f != u32::MAX && labels[f as usize] == label::OBJECT;
            assert_eq!(m == 1, is_obj);
            if is_obj {
                fg += 1;
            } else {
                bg += 1;
            }
        }
    }
    assert!(fg > 1000 && bg > fg, "{fg} {bg}");
}

#[test]
fn to_scene_matches_the_renders() {
    let s = generate(&small(SceneKindSynth::Room, 2));
    let d = s.to_scene();
    assert_eq!(d.frames.len(), 8);
    assert_eq!(d.frames[3].name, "0003");
    assert_eq!(d.frames[3].image_path, PathBuf::from("rgb/0003.png"));
    assert_eq!(d.heldout, vec![0]);
    assert_eq!(d.kind, SceneKind::Indoor);
    assert!(d.is_decoded() && d.has_depth() && d.has_normals() && d.has_masks());
    let wpu = depth_world_per_unit(&s.depths);
    assert_eq!(wpu, 1e-4);
    for v in 0..8 {
        let dm = d.depths[v].as_ref().unwrap();
        for row in 0..48 {
            for col in 0..64 {
                let want = s.depths[v][(row * 64 + col) as usize] as f64;
                let got = dm.get(col, row).unwrap_or(0.0);
                assert!((got - want).abs() <= 0.5 * wpu + 1e-9);
                let n = d.normals[v].as_ref().unwrap().get(col, row);
                let w = s.normals[v][(row * 64 + col) as usize];
                assert!((0..3).all(|k| (n[k] - w[k]).abs() < 0.01));
            }
        }
    }
    let nb = d.normalization.box_to_normalized(&d.bounds);
    assert!(nb.min.min_element() >= -1.0 && nb.max.max_element() <= 1.0);
    assert_eq!(d.frames[0].pose, s.poses[0]);
}

/// Needs the transforms.json and MonoSDF writers of the data crate.
#[test]
fn writes_both_formats() {
    let dir = tempfile::tempdir().unwrap();
    let s = generate(&small(SceneKindSynth::Object, 5));
    let summary = write(&s, dir.path()).unwrap();
    let mesh = geom::ply::read(&summary.mesh_path).unwrap();
    assert_eq!(mesh.faces, s.mesh.faces);
    assert_eq!(mesh.face_labels, s.mesh.face_labels);
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(&summary.info_path).unwrap()).unwrap();
    assert_eq!(info["kind"], "object");
    assert_eq!(info["views"], 8);
    assert!(summary.transforms_path.is_file());
    assert!(dir.path().join("rgb/0000.png").is_file());
    assert!(summary.monosdf_dir.is_dir());
}

/// An octahedron stretched along y (a y-up file's "height"), faces counter-clockwise
/// from outside.
fn tall_octahedron() -> TriMesh {
    let vertices =
        vec![[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, -0.5]];
    let (px, nx, py, ny, pz, nz) = (0, 1, 2, 3, 4, 5);
    let faces = vec![
        [px, py, pz],
        [py, nx, pz],
        [nx, ny, pz],
        [ny, px, pz],
        [py, px, nz],
        [nx, py, nz],
        [ny, nx, nz],
        [px, ny, nz],
    ];
    TriMesh { vertices, faces, ..Default::default() }
}

#[test]
fn a_mesh_object_stands_on_the_ground_at_its_size_and_keeps_its_orientation() {
    let m = tall_octahedron();
    // The file's faces point outwards.
    for f in 0..m.faces.len() {
        let [a, b, c] = m.triangle(f);
        assert!(m.face_normal_scaled(f).dot((a + b + c) / 3.0) > 0.0);
    }
    let o = ObjectMesh::new(&m, Path::new("tall.obj"), UpAxis::Y, 0.5).unwrap();
    let Aabb { min: lo, max: hi } = Aabb::from_points(o.vertices());
    // y was the long axis: it is now z, 0.5 m tall, standing on z = 0, centred on the z axis.
    assert!((hi.z - 0.5).abs() < 1e-12 && lo.z.abs() < 1e-12, "{lo:?} {hi:?}");
    assert!((hi.x - 0.0625).abs() < 1e-12 && (lo.x + 0.0625).abs() < 1e-12);
    assert!((hi.y + lo.y).abs() < 1e-12 && (hi.y - 0.0625).abs() < 1e-12);

    let cfg = SynthConfig { views: 6, width: 64, height: 48, ..SynthConfig::object() };
    let s = generate_object(&cfg, &o);
    assert!(s.mesh.validate().is_ok());
    let labels = s.mesh.face_labels.as_ref().unwrap();
    let object: Vec<usize> = (0..labels.len()).filter(|&f| labels[f] == label::OBJECT).collect();
    assert_eq!(object.len(), 8, "the octahedron's 8 faces and nothing else are the object");
    let centre = DVec3::new(0.0, 0.0, 0.25);
    for &f in &object {
        let [a, b, c] = s.mesh.triangle(f);
        assert!(s.mesh.face_normal_scaled(f).dot((a + b + c) / 3.0 - centre) > 0.0, "face {f} turned inside out");
    }
    assert!(s.bounds.contains(centre) && s.bounds.max.z < 0.7);
    let info = s.object.as_ref().unwrap();
    assert_eq!((info.up, info.size), (UpAxis::Y, 0.5));
    // Every camera sees it, with texture on it, from outside its box.
    for (i, (mask, p)) in s.masks.iter().zip(&s.poses).enumerate() {
        let seen = mask.iter().filter(|&&v| v == 1).count();
        assert!(seen > 20, "view {i}: {seen} object pixels");
        assert!(!s.bounds.contains(p.center()));
    }
    // Solid texture: the object's pixels are not one colour.
    let img = &s.images[0];
    let grey: Vec<f32> = s.masks[0]
        .iter()
        .enumerate()
        .filter(|(_, &v)| v == 1)
        .map(|(i, _)| img.data[i * 3..i * 3 + 3].iter().map(|&c| c as f32).sum::<f32>() / 3.0)
        .collect();
    let mean = grey.iter().sum::<f32>() / grey.len() as f32;
    let var = grey.iter().map(|g| (g - mean).powi(2)).sum::<f32>() / grey.len() as f32;
    assert!(var.sqrt() > 5.0, "object pixels' grey-level std {}", var.sqrt());
}

#[test]
fn unusable_object_meshes_are_refused_with_the_file_named() {
    let m = tall_octahedron();
    let check = |mesh: &TriMesh, size: f64, expect: &str| {
        let e = ObjectMesh::new(mesh, Path::new("bad.obj"), UpAxis::Z, size).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains(expect), "{e}");
    };
    check(&TriMesh::default(), 0.5, "no faces");
    check(&m, 0.0, "size");
    check(&m, 5.0, "size");
    check(&m, f64::NAN, "size");
    let mut nan = m.clone();
    nan.vertices[4][2] = f32::NAN;
    check(&nan, 0.5, "not finite");
    let mut out = m.clone();
    out.faces[0][1] = 99;
    check(&out, 0.5, "vertex 99");
    let flat = TriMesh { vertices: vec![[1.0; 3]; 3], faces: vec![[0, 1, 2]], ..Default::default() };
    check(&flat, 0.5, "no extent");
    let e = ObjectMesh::load(Path::new("/nonexistent/bunny.obj"), UpAxis::Y, 0.5).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/bunny.obj"), "{e}");
}

#[test]
fn the_shared_meshes_load_as_objects() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/meshes");
    if !dir.is_dir() {
        println!("skipping: ../shared/data/meshes not found");
        return;
    }
    for name in ["bunny.obj", "armadillo.obj", "cow.obj"] {
        let o = ObjectMesh::load(&dir.join(name), UpAxis::Y, 0.6).unwrap();
        let hi = Aabb::from_points(o.vertices()).max;
        assert!(hi.max_element() <= 0.6 + 1e-9 && o.faces().len() > 1000, "{name}");
    }
}

/// The default scenes' render times (run with `--ignored --nocapture`); with
/// `SYNTH_PREVIEW_DIR` set, the scenes are also written there for a look.
#[test]
#[ignore]
fn default_room_render_time() {
    for cfg in [SynthConfig::room(), SynthConfig::object()] {
        let t = std::time::Instant::now();
        let s = generate(&cfg);
        println!(
            "{}: {} views {}×{}, {} faces: {:.2} s on {} threads",
            cfg.kind.name(),
            s.poses.len(),
            cfg.width,
            cfg.height,
            s.mesh.faces.len(),
            t.elapsed().as_secs_f64(),
            rayon::current_num_threads()
        );
        if let Some(dir) = std::env::var_os("SYNTH_PREVIEW_DIR") {
            let summary = write(&s, &Path::new(&dir).join(cfg.kind.name())).unwrap();
            println!("written to {}", summary.dir.display());
        }
    }
}
