//! `inspect`'s warnings: cameras far outside the others, duplicate frames, mixed image sizes.

mod common;
use common::small_scene;
use data::inspect::Inspection;
use data::LoadOptions;

fn edit_json(dir: &std::path::Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("transforms.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

fn inspect(dir: &std::path::Path) -> Inspection {
    Inspection::of(&data::load(dir, &LoadOptions { decode: false, ..Default::default() }).unwrap())
}

#[test]
fn a_clean_scene_has_no_warnings() {
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&small_scene(6, 24, 16), dir.path()).unwrap();
    let r = inspect(dir.path());
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert_eq!((r.frames, r.width, r.height, r.has_depth), (6, 24, 16, true));
}

#[test]
fn far_camera_duplicates_and_mixed_sizes_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = small_scene(6, 24, 16);
    // Frame 5: a smaller image.
    scene.images[5] = data::image::Image8::new(12, 8);
    scene.frames[5].intrinsics = scene.frames[5].intrinsics.downscaled(2);
    scene.depths[5] = None;
    scene.normals[5] = None;
    data::formats::transforms_json::write(&scene, dir.path()).unwrap();
    edit_json(dir.path(), |v| {
        // Frame 1 moved 100 units away; frame 3 a copy of frame 2's pose.
        v["frames"][1]["transform_matrix"][0][3] = 100.0.into();
        v["frames"][3]["transform_matrix"] = v["frames"][2]["transform_matrix"].clone();
    });
    let w = inspect(dir.path()).warnings.join("\n");
    assert!(w.contains("frame 0001 is far outside"), "{w}");
    assert!(w.contains("frames 0002 and 0003 have identical poses"), "{w}");
    assert!(w.contains("different sizes: 12×8, 24×16"), "{w}");
}

#[test]
fn a_test_split_holding_every_frame_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&small_scene(3, 24, 16), dir.path()).unwrap();
    std::fs::rename(dir.path().join("transforms.json"), dir.path().join("transforms_test.json")).unwrap();
    let w = inspect(dir.path()).warnings.join("\n");
    assert!(w.contains("all 3 frames are held out") && w.contains("no frame is left to train on"), "{w}");
}

#[test]
fn depth_of_another_size_and_empty_depth_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&small_scene(6, 24, 16), dir.path()).unwrap();
    // Frame 1: a depth map of half the size; frame 2: no valid pixel at all.
    std::fs::write(dir.path().join("depth/0001.png"), data::image::depth_to_png(12, 8, &[2000u16; 96])).unwrap();
    std::fs::write(dir.path().join("depth/0002.png"), data::image::depth_to_png(24, 16, &[0u16; 384])).unwrap();
    for downscale in [1, 2] {
        let opts = LoadOptions { decode: false, downscale, ..Default::default() };
        let w = Inspection::of(&data::load(dir.path(), &opts).unwrap()).warnings.join("\n");
        assert!(w.contains("0001.png: depth map is 12×8 but the image of frame 0001 is 24×16"), "{downscale}: {w}");
        assert!(w.contains("0002.png of frame 0002 has no valid pixel"), "{downscale}: {w}");
    }
    // Decoded (as training loads it), the empty one is warned about too.
    std::fs::write(dir.path().join("depth/0001.png"), data::image::depth_to_png(24, 16, &[2000u16; 384])).unwrap();
    let s = data::load(dir.path(), &LoadOptions::default()).unwrap();
    assert!(s.warnings.iter().any(|w| w.contains("0002.png of frame 0002 has no valid pixel")), "{:?}", s.warnings);
}
