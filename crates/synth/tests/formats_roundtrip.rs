//! A built-in scene written in every format the project writes and loaded back: cameras,
//! poses and rays agree to 1e-5, and pixel rays hit the ground-truth mesh at the stored depth.

use data::{formats, LoadOptions, Scene};
use geom::{Bvh, Ray};
use glam::DVec2;

fn small_room() -> synth::SynthScene {
    let mut cfg = synth::SynthConfig::room();
    cfg.views = 6;
    cfg.width = 80;
    cfg.height = 60;
    synth::generate(&cfg)
}

fn assert_same_cameras(what: &str, a: &Scene, b: &Scene) {
    assert_eq!(a.frames.len(), b.frames.len(), "{what}: frame count");
    for (i, (fa, fb)) in a.frames.iter().zip(&b.frames).enumerate() {
        let (ka, kb) = (&fa.intrinsics, &fb.intrinsics);
        for (x, y) in [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)] {
            assert!((x - y).abs() < 1e-5, "{what} frame {i}: intrinsics {ka:?} vs {kb:?}");
        }
        assert!((fa.pose.center() - fb.pose.center()).length() < 1e-5, "{what} frame {i}: centre");
        assert!(
            (fa.pose.rotation - fb.pose.rotation).abs().to_cols_array().iter().all(|v| *v < 1e-5),
            "{what} frame {i}: rotation"
        );
        for px in [DVec2::new(0.5, 0.5), DVec2::new(40.5, 30.5), DVec2::new(79.5, 59.5)] {
            let (ra, rb) = (geom::pixel_ray(ka, &fa.pose, px), geom::pixel_ray(kb, &fb.pose, px));
            assert!(
                (ra.origin - rb.origin).length() < 1e-5 && (ra.direction - rb.direction).length() < 1e-5,
                "{what}: rays"
            );
        }
    }
}

/// Median |hit distance − stored depth| over every 7th pixel, relative to the scene size.
fn median_depth_error(scene: &Scene, bvh: &Bvh, size: f64) -> f64 {
    let mut errs = Vec::new();
    for (f, d) in scene.frames.iter().zip(&scene.depths) {
        let d = d.as_ref().expect("depth decoded");
        for row in (0..d.height).step_by(7) {
            for col in (0..d.width).step_by(7) {
                let Some(z) = d.get(col, row) else { continue };
                let ray: Ray = geom::pixel_center_ray(&f.intrinsics, &f.pose, col, row);
                if let Some(hit) = bvh.intersect(&ray, f64::INFINITY) {
                    errs.push((hit.t * ray.z_scale - z).abs());
                }
            }
        }
    }
    assert!(errs.len() > 100, "enough depth samples");
    errs.sort_by(|a, b| a.total_cmp(b));
    errs[errs.len() / 2] / size
}

#[test]
fn every_writable_format_round_trips() {
    let room = small_room();
    let reference = room.to_scene();
    let bvh = Bvh::build(&room.mesh);
    let size = room.bounds.diagonal();
    let writers: [(&str, fn(&Scene, &std::path::Path) -> data::Result<()>, data::Format); 5] = [
        ("transforms-json", formats::transforms_json::write, data::Format::TransformsJson),
        ("monosdf", formats::idr_npz::write, data::Format::IdrNpz),
        ("colmap", formats::colmap::write, data::Format::Colmap),
        ("neural-rgbd", formats::neural_rgbd::write, data::Format::NeuralRgbd),
        ("rgbd-frames", formats::rgbd_frames::write, data::Format::RgbdFrames),
    ];
    for (name, write, format) in writers {
        let dir = tempfile::tempdir().unwrap();
        write(&reference, dir.path()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(data::detect(dir.path()).unwrap(), format, "{name}: detected format");
        let back = data::load(dir.path(), &LoadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_same_cameras(name, &reference, &back);
        assert_eq!(back.images, reference.images, "{name}: pixels");
        if back.depths.iter().any(|d| d.is_some()) {
            let err = median_depth_error(&back, &bvh, size);
            // MonoSDF depth is kept in the normalised frame but converts back exactly.
            assert!(err < 1e-4, "{name}: median depth error {err:.2e} of the scene size");
        }
    }
}
