//! Round trips through the formats the project writes: write a scene, load it back, and
//! compare cameras, poses, rays and pixels.

mod common;
use common::small_scene;
use data::{LoadOptions, Scene};
use glam::DVec2;

fn assert_same_cameras(a: &Scene, b: &Scene) {
    assert_eq!(a.frames.len(), b.frames.len());
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        let (ka, kb) = (&fa.intrinsics, &fb.intrinsics);
        for (x, y) in [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)] {
            assert!((x - y).abs() < 1e-5, "intrinsics differ: {ka:?} vs {kb:?}");
        }
        assert_eq!((ka.width, ka.height), (kb.width, kb.height));
        assert!((fa.pose.center() - fb.pose.center()).length() < 1e-5);
        assert!((fa.pose.rotation - fb.pose.rotation).abs().to_cols_array().iter().all(|v| *v < 1e-5));
        for px in
            [DVec2::new(0.5, 0.5), DVec2::new(17.5, 3.5), DVec2::new(ka.width as f64 - 0.5, ka.height as f64 - 0.5)]
        {
            let ra = geom::pixel_ray(ka, &fa.pose, px);
            let rb = geom::pixel_ray(kb, &fb.pose, px);
            assert!((ra.origin - rb.origin).length() < 1e-5 && (ra.direction - rb.direction).length() < 1e-5);
        }
    }
}

#[test]
fn transforms_json_round_trip() {
    let s = small_scene(5, 48, 32);
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&s, dir.path()).unwrap();
    assert_eq!(data::detect(dir.path()).unwrap(), data::Format::TransformsJson);
    let b = data::load(dir.path(), &LoadOptions::default()).unwrap();
    assert_same_cameras(&s, &b);
    assert_eq!(b.images, s.images);
    for (da, db) in s.depths.iter().zip(&b.depths) {
        let (da, db) = (da.as_ref().unwrap(), db.as_ref().unwrap());
        for j in [0u32, 100, 700] {
            let (x, y) = (j % 48, j / 48);
            let (a, b) = (da.get(x, y).unwrap(), db.get(x, y).unwrap());
            assert!((a - b).abs() < 2e-4, "depth {a} vs {b} at ({x}, {y})");
        }
    }
    assert_eq!(b.heldout, vec![0]);
}

#[test]
fn monosdf_round_trip() {
    let s = small_scene(4, 40, 30);
    let dir = tempfile::tempdir().unwrap();
    data::formats::idr_npz::write(&s, dir.path()).unwrap();
    assert_eq!(data::detect(dir.path()).unwrap(), data::Format::IdrNpz);
    let b = data::load(dir.path(), &LoadOptions::default()).unwrap();
    assert_same_cameras(&s, &b);
    assert_eq!(b.images, s.images);
    // The dataset's own normalisation (scale_mat) is kept.
    assert!((b.normalization.scale - 0.25).abs() < 1e-12);
    assert!((b.normalization.center - s.normalization.center).length() < 1e-12);
    // Depth stored in the normalised frame comes back in world units; normals survive.
    let (da, db) = (s.depths[1].as_ref().unwrap(), b.depths[1].as_ref().unwrap());
    assert!((da.get(5, 7).unwrap() - db.get(5, 7).unwrap()).abs() < 1e-3);
    assert_eq!(db.kind, data::DepthKind::Relative);
    let n = b.normals[2].as_ref().unwrap().get(3, 3);
    assert!((n[1] - 0.6).abs() < 0.01 && (n[2] + 0.8).abs() < 0.01);
}

#[test]
fn downscale_halves_images_and_intrinsics() {
    let s = small_scene(2, 48, 32);
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&s, dir.path()).unwrap();
    let b = data::load(dir.path(), &LoadOptions { downscale: 2, ..Default::default() }).unwrap();
    assert_eq!((b.images[0].width, b.images[0].height), (24, 16));
    assert!((b.frames[0].intrinsics.fx - 20.0).abs() < 1e-9);
    assert_eq!(b.depths[0].as_ref().unwrap().width, 24);
}

/// instant-ngp's `aabb_scale` cube, mapped back through `scale` and `offset`, is the scene
/// box when no depth gives a better one.
#[test]
fn transforms_json_declared_box() {
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&small_scene(4, 24, 16), dir.path()).unwrap();
    let p = dir.path().join("transforms.json");
    let edit = |extra: &[(&str, serde_json::Value)]| {
        let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        for f in v["frames"].as_array_mut().unwrap() {
            f.as_object_mut().unwrap().remove("depth_path");
        }
        for (k, val) in extra {
            v[*k] = val.clone();
        }
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    };
    let load = || data::load(dir.path(), &LoadOptions { decode: false, ..Default::default() }).unwrap();
    // Defaults: scale 0.33, offset (0.5, 0.5, 0.5): a cube of half-side 4/(2·0.33) at the origin.
    edit(&[("aabb_scale", 4.0.into())]);
    let s = load();
    assert!(s.normalization_source.contains("aabb_scale"), "{}", s.normalization_source);
    assert!(s.bounds.center().length() < 1e-9);
    assert!((s.bounds.extent() - glam::DVec3::splat(4.0 / 0.33)).length() < 1e-9, "{:?}", s.bounds);
    // Given scale and offset move and size it: centre (0.5 − offset)/scale.
    edit(&[("aabb_scale", 2.0.into()), ("scale", 0.5.into()), ("offset", serde_json::json!([0.0, 0.5, 1.0]))]);
    let s = load();
    assert!((s.bounds.center() - glam::DVec3::new(1.0, 0.0, -1.0)).length() < 1e-9, "{:?}", s.bounds);
    assert!((s.bounds.extent() - glam::DVec3::splat(4.0)).length() < 1e-9, "{:?}", s.bounds);
    // A malformed offset is an error naming the file.
    edit(&[("offset", serde_json::json!([0.0, 0.5]))]);
    let e = data::load(dir.path(), &LoadOptions { decode: false, ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("transforms.json") && e.contains("offset"), "{e}");
}
