//! Helpers shared by the data crate's integration tests.
#![allow(dead_code)]

use data::image::{DepthMap, Image8, NormalMap};
use data::{DepthEncoding, DepthKind, DepthSource, Format, Frame, Scene, Split};
use geom::{Convention, Intrinsics, Normalization, Pose};
use glam::DVec3;
use std::path::{Path, PathBuf};

/// `../shared/data/NAME` beside the repository, or `None` (with a message) when absent.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data/{name} not found");
        None
    }
}

/// A small decoded scene: `n` cameras on a circle looking at the origin, patterned images,
/// a depth map of a plane and constant normals.
pub fn small_scene(n: usize, w: u32, h: u32) -> Scene {
    let mut s = Scene::empty(Format::TransformsJson, PathBuf::from("memory"), Convention::OpenCv);
    let k = Intrinsics::pinhole(40.0, 41.0, w as f64 / 2.0 + 0.3, h as f64 / 2.0 - 0.2, w, h);
    for i in 0..n {
        let a = i as f64 / n as f64 * std::f64::consts::TAU;
        let eye = DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 1.0 + 0.1 * i as f64);
        let pose = Pose::look_at(eye, DVec3::new(0.1, 0.0, 0.2), DVec3::Z).unwrap();
        let name = format!("{i:04}");
        s.frames.push(Frame {
            name: name.clone(),
            image_path: PathBuf::from(format!("rgb/{name}.png")),
            intrinsics: k,
            pose,
            split: Split::Train,
            depth: Some(DepthSource {
                path: PathBuf::new(),
                encoding: DepthEncoding::Png16 { world_per_unit: 1e-3 },
                kind: DepthKind::Metric,
            }),
            normal_path: None,
            mask_path: None,
        });
        let mut img = Image8::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.set(x, y, [(x * 7 + i as u32 * 13) as u8, (y * 11) as u8, ((x ^ y) * 5) as u8]);
            }
        }
        s.images.push(img);
        let depth: Vec<f32> = (0..w * h).map(|j| 2.0 + 0.01 * (j % w) as f32).collect();
        s.depths.push(Some(DepthMap::from_f32(w, h, &depth, DepthKind::Metric)));
        s.normals.push(Some(NormalMap {
            width: w,
            height: h,
            data: vec![NormalMap::encode([0.0, 0.6, -0.8]); (w * h) as usize],
        }));
        s.masks.push(None);
    }
    s.normalization = Normalization { center: DVec3::new(0.1, 0.0, 0.2), scale: 0.25 };
    s.normalization_source = "test".into();
    s
}
