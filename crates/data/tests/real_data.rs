//! The real datasets in ../shared/data: format detection, frame counts and intrinsics.
//! Each test skips with a message when the data is absent (a user's clone has none).

mod common;
use common::shared_data;
use data::{LoadOptions, SceneKind};

fn describe(p: &std::path::Path) -> data::Scene {
    data::load(p, &LoadOptions { decode: false, ..Default::default() }).unwrap()
}

#[test]
fn fox() {
    let Some(p) = shared_data("fox") else { return };
    let s = describe(&p);
    assert_eq!(s.format, data::Format::TransformsJson);
    assert_eq!(s.frames.len(), 67);
    let k = &s.frames[0].intrinsics;
    assert_eq!((k.width, k.height), (1080, 1920));
    assert!(!k.distortion.is_none(), "fox has OpenCV distortion");
    assert_eq!(s.aabb_scale, Some(4.0));
    // The capture's declared box (aabb_scale 4 at instant-ngp's default scale 0.33) holds
    // the wall behind the fox and the cameras; the tight box around where the cameras
    // look would leave a third of the rays outside it, where nothing can be fitted.
    assert!(s.normalization_source.contains("aabb_scale"), "{}", s.normalization_source);
    assert!((s.bounds.extent().x - 4.0 / 0.33).abs() < 1e-6, "{:?}", s.bounds);
    assert!(s.frames.iter().all(|f| s.bounds.contains(f.pose.center())));
    assert_eq!(s.kind, SceneKind::Indoor);
}

#[test]
fn lego() {
    let Some(p) = shared_data("lego") else { return };
    let s = describe(&p);
    assert_eq!(s.format, data::Format::TransformsJson);
    assert_eq!(s.frames.len(), 100);
    let k = &s.frames[0].intrinsics;
    assert_eq!((k.width, k.height), (800, 800));
    assert!((k.fx - 1111.111).abs() < 0.01, "fx = {}", k.fx);
    assert_eq!(s.heldout.len(), 13); // every 8th of 100
    assert_eq!(s.kind, SceneKind::Object);
    // The lego sits at the origin inside [-1.5, 1.5]³.
    assert!(s.bounds.center().length() < 0.5 && s.bounds.extent().max_element() < 4.0);
}

#[test]
fn lego_decodes_rgba_on_white_at_half_resolution() {
    let Some(p) = shared_data("lego") else { return };
    let s = data::load(&p, &LoadOptions { downscale: 2, ..Default::default() }).unwrap();
    assert_eq!((s.images[0].width, s.images[0].height), (400, 400));
    assert_eq!(s.images[0].get(0, 0), [1.0, 1.0, 1.0], "transparent corner composited on white");
    assert!(s.masks[0].is_some(), "alpha becomes a mask");
}

#[test]
fn seven_scenes() {
    let Some(p) = shared_data("7scenes-50") else { return };
    let s = describe(&p);
    assert_eq!(s.format, data::Format::RgbdFrames);
    assert_eq!(s.frames.len(), 50);
    let k = &s.frames[0].intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy, k.width, k.height), (585.0, 585.0, 320.0, 240.0, 640, 480));
    assert!(s.has_depth());
    assert_eq!(s.kind, SceneKind::Indoor);
}
