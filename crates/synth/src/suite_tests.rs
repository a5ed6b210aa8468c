//! Checks of the procedural rooms and the suite: deterministic, cameras where a person
//! could stand, every kind covered, lighting that shades plain walls, camera
//! imperfections of the size asked for, and RGB-only layouts the loaders read.

use crate::procedural::{CameraPath, Lighting, RoomSpec, CAMERA_MIN_Z, WALL_MARGIN};
use crate::suite::{self, MemberScene, Sizes};
use crate::{generate_procedural, ObjectMesh, UpAxis};
use geom::label;
use glam::DVec3;

fn small(seed: u64, lighting: Lighting, path: CameraPath) -> RoomSpec {
    RoomSpec { views: 10, width: 48, height: 36, ..RoomSpec::random(seed, lighting, path) }
}

fn sculpture() -> ObjectMesh {
    let m = geom::TriMesh {
        vertices: vec![
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, -1.0],
        ],
        faces: vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [5, 2, 1], [5, 3, 2], [5, 4, 3], [5, 1, 4]],
        ..Default::default()
    };
    ObjectMesh::new(&m, std::path::Path::new("octahedron"), UpAxis::Z, 0.5).unwrap()
}

#[test]
fn procedural_rooms_are_deterministic_and_differ_by_seed() {
    let meshes = [sculpture()];
    let a = generate_procedural(&small(5, Lighting::Point, CameraPath::Walk), &meshes);
    let b = generate_procedural(&small(5, Lighting::Point, CameraPath::Walk), &meshes);
    assert_eq!((&a.images, &a.poses, &a.mesh), (&b.images, &b.poses, &b.mesh));
    let c = generate_procedural(&small(6, Lighting::Point, CameraPath::Walk), &meshes);
    assert_ne!(a.mesh, c.mesh);
    assert_ne!(a.poses, c.poses);
}

/// Every camera of every path kind stands inside the room, clear of the walls and at
/// standing height, sees something at every pixel (the room is closed) and nothing closer
/// than 15 cm (it is not inside or against furniture); furniture that is not against a
/// wall is lower than the cameras.
#[test]
fn cameras_stand_where_a_person_could_and_furniture_leaves_them_room() {
    for (i, path) in CameraPath::ALL.into_iter().enumerate() {
        for seed in 0..3u64 {
            let spec = small(seed * 7 + i as u64, Lighting::ALL[seed as usize % 4], path);
            let s = generate_procedural(&spec, &[sculpture()]);
            let size = DVec3::from(spec.size);
            for (v, p) in s.poses.iter().enumerate() {
                let c = p.center();
                let lo = DVec3::new(WALL_MARGIN, WALL_MARGIN, CAMERA_MIN_Z) - 1e-9;
                let hi = DVec3::new(size.x - WALL_MARGIN, size.y - WALL_MARGIN, 1.8) + 1e-9;
                assert!(c.cmpge(lo).all() && c.cmple(hi).all(), "{path:?} seed {seed} view {v} at {c} in {size}");
                let d = &s.depths[v];
                assert!(d.iter().all(|&z| z > 0.15), "{path:?} seed {seed} view {v}: a surface closer than 15 cm");
            }
            let labels = s.mesh.face_labels.as_deref().unwrap();
            for (f, face) in s.mesh.faces.iter().enumerate() {
                if labels[f] != label::OBJECT {
                    continue;
                }
                for &k in face {
                    let q = s.mesh.vertices[k as usize];
                    let q = DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                    let to_wall = q.x.min(q.y).min(size.x - q.x).min(size.y - q.y);
                    assert!(
                        q.z < CAMERA_MIN_Z - 0.05 || to_wall < WALL_MARGIN - 0.05,
                        "{path:?} seed {seed}: furniture at {q} stands in the cameras' space"
                    );
                }
            }
        }
    }
}

/// The mean brightness of the pixels that see a wall, per view, and its spread within each
/// view: the largest ratio of the 90th to the 10th percentile over the views.
fn wall_shading_spread(spec: &RoomSpec) -> f64 {
    let s = generate_procedural(spec, &[]);
    let labels = s.mesh.face_labels.clone().unwrap();
    let mut worst: f64 = 1.0;
    for (v, img) in s.images.iter().enumerate() {
        let mut lum: Vec<f64> = s.face_ids[v]
            .iter()
            .enumerate()
            .filter(|(_, &f)| f != u32::MAX && labels[f as usize] == label::WALL)
            .map(|(i, _)| img.data[3 * i..3 * i + 3].iter().map(|&c| c as f64).sum::<f64>())
            .collect();
        if lum.len() < 200 {
            continue;
        }
        lum.sort_by(f64::total_cmp);
        let q = |t: f64| lum[((lum.len() - 1) as f64 * t) as usize];
        worst = worst.max(q(0.9) / q(0.1).max(1.0));
    }
    worst
}

/// On walls with no texture at all, bare bulbs leave strong shading gradients and the
/// nearly even light of the built-in room's kind weak ones.
#[test]
fn point_lights_shade_plain_walls_and_even_light_hardly_does() {
    let plain = |lighting| RoomSpec {
        plain_walls: 4,
        furniture: 0,
        views: 12,
        width: 64,
        height: 48,
        ..RoomSpec::random(11, lighting, CameraPath::Ring)
    };
    let point = wall_shading_spread(&plain(Lighting::Point));
    let even = wall_shading_spread(&plain(Lighting::Even));
    assert!(point > 1.5, "bulbs: brightest/darkest wall pixels {point:.2}");
    assert!(even < point, "even light {even:.2} vs bulbs {point:.2}");
}

/// The recorded poses are off by about what was asked for; the rendered ones are exact.
#[test]
fn pose_error_is_of_the_size_asked_for() {
    let spec = RoomSpec {
        views: 200,
        width: 8,
        height: 6,
        pose_noise_deg: 0.5,
        pose_noise_m: 0.01,
        ..small(3, Lighting::Area, CameraPath::Loop)
    };
    let s = generate_procedural(&spec, &[]);
    let (mut angle2, mut shift2) = (0.0, 0.0);
    for (p, r) in s.poses.iter().zip(&s.recorded_poses) {
        let d = r.rotation * p.rotation.transpose();
        let cos = ((d.x_axis.x + d.y_axis.y + d.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
        angle2 += cos.acos().to_degrees().powi(2);
        shift2 += (r.center() - p.center()).length_squared();
    }
    let n = s.poses.len() as f64;
    let (angle, shift) = ((angle2 / n).sqrt(), (shift2 / n).sqrt());
    assert!((0.4..0.6).contains(&angle), "RMS rotation error {angle:.3}°");
    assert!((0.008..0.012).contains(&shift), "RMS centre error {shift:.4} m");
    let clean = generate_procedural(&RoomSpec { pose_noise_deg: 0.0, pose_noise_m: 0.0, ..spec }, &[]);
    assert_eq!(clean.poses, clean.recorded_poses);
    assert_eq!(clean.poses, s.poses, "the pose error changed where the views were rendered from");
}

/// Exposure changes make the same room's frames brighter and darker as a whole.
#[test]
fn exposure_changes_scale_whole_frames() {
    let spec = RoomSpec { views: 20, width: 32, height: 24, ..small(8, Lighting::Area, CameraPath::Sweep) };
    let plain = generate_procedural(&spec, &[]);
    let varied = generate_procedural(&RoomSpec { exposure_stops: 0.3, white_balance: 0.05, ..spec }, &[]);
    let mean = |img: &data::image::Image8| img.data.iter().map(|&c| c as f64).sum::<f64>() / img.data.len() as f64;
    let ratios: Vec<f64> = plain.images.iter().zip(&varied.images).map(|(a, b)| mean(b) / mean(a)).collect();
    let (lo, hi) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| (lo.min(r), hi.max(r)));
    assert!(hi / lo > 1.2, "{ratios:?}");
}

/// Eight members see every lighting kind, every path, both imperfections and both
/// resolutions; the first is the built-in room.
#[test]
fn eight_members_cover_every_kind() {
    let m = suite::members(8, 0);
    assert!(matches!(&m[0].scene, MemberScene::BuiltIn(c) if *c == crate::SynthConfig::room()));
    let specs: Vec<&RoomSpec> = m[1..]
        .iter()
        .map(|x| match &x.scene {
            MemberScene::Procedural(s) => s,
            MemberScene::BuiltIn(_) => panic!("{} is not procedural", x.name),
        })
        .collect();
    for l in Lighting::ALL {
        assert!(specs.iter().any(|s| s.lighting == l), "no {l:?} lighting");
    }
    for p in CameraPath::ALL {
        assert!(specs.iter().any(|s| s.path == p), "no {p:?} path");
    }
    assert!(specs.iter().any(|s| s.exposure_stops > 0.0) && specs.iter().any(|s| s.pose_noise_deg > 0.0));
    assert!(specs.iter().any(|s| s.width == 640) && specs.iter().any(|s| s.width == 320));
    for s in &specs {
        assert!((60..=300).contains(&s.views), "{} views", s.views);
        let [x, y, z] = s.size;
        assert!((3.0..=8.0).contains(&x) && (3.0..=6.0).contains(&y) && (2.4..=3.2).contains(&z), "{:?}", s.size);
    }
    let names: std::collections::BTreeSet<_> = m.iter().map(|x| x.name.clone()).collect();
    assert_eq!(names.len(), 8, "names repeat: {names:?}");
    assert_eq!(suite::members(8, 0), m, "the suite changes between calls");
    assert_ne!(suite::members(8, 1)[1], m[1], "the seed changes nothing");
}

/// A written member holds images and poses only in both layouts, the loaders read both,
/// the MonoSDF one with the scene's own normalisation, and the ground truth lies beside.
#[test]
fn members_are_written_rgb_only_in_two_layouts() {
    let dir = tempfile::tempdir().unwrap();
    let sizes = Sizes { views: Some(9), width: Some(40), height: Some(30) };
    let member = suite::members(2, 0).pop().unwrap().resized(sizes);
    let scene = member.generate(&[]);
    let paths = suite::write(&member, &scene, &dir.path().join(&member.name)).unwrap();
    assert!(paths.is_complete());
    for layout in [&paths.monosdf, &paths.transforms] {
        let files: Vec<String> = walk(layout);
        assert!(
            files.iter().all(|f| f.ends_with(".png") && f.contains("rgb")
                || f.ends_with("cameras.npz")
                || f.ends_with("transforms.json")),
            "{}: more than images and cameras: {files:?}",
            layout.display()
        );
        let s = data::load(layout, &data::LoadOptions::default()).unwrap();
        assert_eq!(s.frames.len(), 9);
        assert!(!s.has_depth() && !s.has_normals() && s.points.is_empty());
        let (got, want) = (&s.frames[3].pose, &scene.recorded_poses[3]);
        assert!(got.rotation.abs_diff_eq(want.rotation, 1e-12) && got.translation.abs_diff_eq(want.translation, 1e-12));
    }
    let text = std::fs::read_to_string(paths.transforms.join("transforms.json")).unwrap();
    for key in ["aabb", "depth", "scale", "mask", "normal", "ply_file_path"] {
        assert!(!text.contains(key), "transforms.json names '{key}'");
    }
    let mono = data::load(&paths.monosdf, &data::LoadOptions { decode: false, ..Default::default() }).unwrap();
    let expected = geom::Normalization::fit_box(&scene.bounds, 0.1);
    assert!((mono.normalization.scale - expected.scale).abs() < 1e-9 * expected.scale);
    let gt = geom::read_mesh(&paths.mesh_gt).unwrap();
    assert_eq!(gt.faces.len(), scene.mesh.faces.len());
    assert!(gt.face_labels.is_some());
    assert_eq!(walk(&paths.dir.join("gt").join("depth")).len(), 9);
}

fn walk(dir: &std::path::Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p.to_string_lossy().into_owned());
        }
    }
    out
}

/// Loaded from its poses-only layout (no box, depth or points), a room seen by a ring of
/// cameras looking inward is a room, and its box comes from the photographs: it holds
/// the room, plain ceiling included, and is no looser than a declared cube. The object scene without depth stays an
/// object.
#[test]
fn poses_only_layouts_get_their_bounds_and_kind_from_the_photographs() {
    let dir = tempfile::tempdir().unwrap();
    let spec =
        RoomSpec { views: 48, width: 160, height: 120, ..RoomSpec::random(21, Lighting::Area, CameraPath::Ring) };
    let member = suite::Member { name: "ring".into(), scene: MemberScene::Procedural(spec) };
    let scene = member.generate(&[]);
    let paths = suite::write(&member, &scene, dir.path()).unwrap();
    let s = data::load(&paths.transforms, &data::LoadOptions { decode: false, ..Default::default() }).unwrap();
    assert_eq!(s.kind, data::SceneKind::Indoor, "{}", s.kind_source);
    assert!(s.normalization_source.contains("photographs"), "{}", s.normalization_source);
    let room = scene.bounds;
    let volume = |b: &geom::Aabb| b.extent().max(DVec3::ZERO).element_product();
    let shared = geom::Aabb::new(s.bounds.min.max(room.min), s.bounds.max.min(room.max));
    // Nearly all of the room, its plain ceiling included; and no looser than the cube a
    // MonoSDF scale_mat declares (3.6 to 5.8 times the seen room on the suite), which the
    // prior shrinks to what it fills.
    assert!(volume(&shared) > 0.95 * volume(&room), "box {:?} holds too little of the room {room:?}", s.bounds);
    assert!(s.bounds.max.z >= room.max.z, "box {:?} cuts the ceiling of the room {room:?}", s.bounds);
    assert!(volume(&s.bounds) < 5.0 * volume(&room), "box {:?} is far larger than the room {room:?}", s.bounds);

    let object =
        crate::generate(&crate::SynthConfig { views: 24, width: 96, height: 72, ..crate::SynthConfig::object() });
    let mut ds = object.to_scene();
    ds.depths = vec![None; ds.frames.len()];
    for f in &mut ds.frames {
        f.depth = None;
    }
    let odir = dir.path().join("object");
    data::formats::transforms_json::write(&ds, &odir).unwrap();
    let o = data::load(&odir, &data::LoadOptions { decode: false, ..Default::default() }).unwrap();
    assert_eq!(o.kind, data::SceneKind::Object, "{} / {}", o.kind_source, o.normalization_source);
}
