//! Decoded test scenes and comparisons shared by the format modules' tests.

use crate::image::{depth_to_png, load_depth, load_rgb, DepthMap, Image8};
use crate::scene::{Background, DepthKind, Format, Frame, Scene, Split};
use geom::{Convention, Intrinsics, Pose};
use glam::DVec3;
use std::path::{Path, PathBuf};

pub const W: u32 = 32;
pub const H: u32 = 24;

/// A decoded scene of `names.len()` frames of 32×24 pixels looking at a point near the
/// origin from different heights and sides, with a colour pattern and, optionally,
/// metric depth (pixel (0, 0) invalid).
pub fn decoded_scene(format: Format, names: &[&str], k: Intrinsics, with_depth: bool) -> Scene {
    let mut scene = Scene::empty(format, PathBuf::from("in-memory"), Convention::OpenCv);
    for (i, name) in names.iter().enumerate() {
        let a = 0.2 + 1.3 * i as f64;
        let eye = DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.5 + 0.3 * i as f64);
        let pose = Pose::look_at(eye, DVec3::new(0.1, -0.2, 0.3), DVec3::Z).expect("eye and target differ");
        scene.frames.push(Frame {
            name: name.to_string(),
            image_path: PathBuf::from(format!("{name}.png")),
            intrinsics: k,
            pose,
            split: Split::Train,
            depth: None,
            normal_path: None,
            mask_path: None,
        });
        let mut img = Image8::new(W, H);
        for row in 0..H {
            for col in 0..W {
                img.set(
                    col,
                    row,
                    [(col * 7 + i as u32 * 30) as u8, (row * 11) as u8, ((col + row) * 3 + i as u32 * 50) as u8],
                );
            }
        }
        scene.images.push(img);
        let depth: Vec<f32> = (0..W * H)
            .map(|p| if p == 0 { 0.0 } else { 1.0 + 0.02 * (p % W) as f32 + 0.03 * (p / W) as f32 + 0.25 * i as f32 })
            .collect();
        scene.depths.push(with_depth.then(|| DepthMap::from_f32(W, H, &depth, DepthKind::Metric)));
    }
    scene
}

/// Names, intrinsics and poses of `read` agree with `orig`.
pub fn assert_same_cameras(orig: &Scene, read: &Scene) {
    assert_eq!(orig.frames.len(), read.frames.len(), "frame count");
    for (a, b) in orig.frames.iter().zip(&read.frames) {
        assert_eq!(a.name, b.name);
        let (ka, kb) = (&a.intrinsics, &b.intrinsics);
        assert_eq!((ka.width, ka.height), (kb.width, kb.height), "{}", a.name);
        for (x, y) in [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)] {
            assert!((x - y).abs() < 1e-9, "{}: intrinsics {ka:?} vs {kb:?}", a.name);
        }
        assert_eq!(ka.distortion, kb.distortion, "{}", a.name);
        assert_eq!(ka.fisheye, kb.fisheye, "{}", a.name);
        assert!((a.pose.center() - b.pose.center()).length() < 1e-5, "{}: centre {:?} vs {:?}", a.name, a.pose, b.pose);
        assert!(
            (a.pose.rotation - b.pose.rotation).abs_diff_eq(glam::DMat3::ZERO, 1e-5),
            "{}: {:?} vs {:?}",
            a.name,
            a.pose,
            b.pose
        );
        assert_eq!(b.split, Split::Train);
    }
}

/// The images (exactly) and depths (to the millimetre quantisation) read back from the
/// files `read` points at agree with `orig`'s decoded pixels.
pub fn assert_same_pixels(orig: &Scene, read: &Scene) {
    for (i, f) in read.frames.iter().enumerate() {
        let (img, _) = load_rgb(&f.image_path, 1, Background::White).expect("written image decodes");
        assert_eq!(img, orig.images[i], "{}", f.name);
        match (&orig.depths[i], &f.depth) {
            (Some(d), Some(src)) => {
                let back = load_depth(src, 1).expect("written depth decodes");
                for row in 0..H {
                    for col in 0..W {
                        match (d.get(col, row), back.get(col, row)) {
                            (Some(x), Some(y)) => {
                                assert!((x - y).abs() < 1e-3, "{} ({col}, {row}): {x} vs {y}", f.name)
                            }
                            (None, None) => {}
                            other => panic!("{} ({col}, {row}): validity differs: {other:?}", f.name),
                        }
                    }
                }
            }
            (None, None) => {}
            other => panic!("{}: depth presence differs: {other:?}", f.name),
        }
    }
}

/// Writes an image as JPEG or PNG, by the path's extension, creating its folder.
pub fn write_image(path: &Path, img: &Image8) {
    std::fs::create_dir_all(path.parent().expect("a file in a folder")).unwrap();
    let bytes = if path.extension().is_some_and(|e| e == "jpg" || e == "jpeg") {
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 95)
            .encode(&img.data, img.width, img.height, image::ExtendedColorType::Rgb8)
            .expect("encode JPEG");
        out
    } else {
        img.to_png()
    };
    std::fs::write(path, bytes).unwrap();
}

/// Writes a depth map as a 16-bit PNG with `units_per_world` stored integers per world unit
/// (1000 for millimetres), creating its folder.
pub fn write_depth_png(path: &Path, d: &DepthMap, units_per_world: f64) {
    std::fs::create_dir_all(path.parent().expect("a file in a folder")).unwrap();
    let data: Vec<u16> = d
        .data
        .iter()
        .map(|&v| {
            if v == 0 {
                0
            } else {
                (v as f64 * d.world_per_unit * units_per_world).round().clamp(1.0, 65534.0) as u16
            }
        })
        .collect();
    std::fs::write(path, depth_to_png(d.width, d.height, &data)).unwrap();
}

/// [`write_depth_png`] in millimetres.
pub fn write_mm_depth(path: &Path, d: &DepthMap) {
    write_depth_png(path, d, 1000.0);
}
