//! The catalogue of bad inputs: each kind gives an error that names the offending file
//! and says what is wrong, never a panic.

mod common;
use common::small_scene;
use data::LoadOptions;
use std::path::Path;

/// A valid transforms.json dataset of 3 frames in a fresh temporary folder.
fn valid_dataset() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    data::formats::transforms_json::write(&small_scene(3, 24, 16), dir.path()).unwrap();
    dir
}

fn load_err(p: &Path) -> String {
    match data::load(p, &LoadOptions::default()) {
        Ok(_) => panic!("loading {} should fail", p.display()),
        Err(e) => e.to_string(),
    }
}

fn edit_json(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("transforms.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

fn assert_names(msg: &str, file: &str, what: &str) {
    assert!(msg.contains(file), "error should name {file}: {msg}");
    assert!(msg.contains(what), "error should say '{what}': {msg}");
}

#[test]
fn missing_image() {
    let d = valid_dataset();
    std::fs::remove_file(d.path().join("rgb/0001.png")).unwrap();
    assert_names(&load_err(d.path()), "0001.png", "not found");
}

#[test]
fn unreadable_image() {
    let d = valid_dataset();
    std::fs::write(d.path().join("rgb/0002.png"), b"this is not a png").unwrap();
    assert_names(&load_err(d.path()), "0002.png", "cannot read image");
}

#[test]
fn empty_image_file() {
    let d = valid_dataset();
    std::fs::write(d.path().join("rgb/0000.png"), b"").unwrap();
    assert_names(&load_err(d.path()), "0000.png", "image");
}

#[test]
fn truncated_json() {
    let d = valid_dataset();
    let p = d.path().join("transforms.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, &text[..text.len() / 2]).unwrap();
    assert_names(&load_err(d.path()), "transforms.json", "invalid JSON");
}

#[test]
fn nan_pose() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][1]["transform_matrix"][0][3] = serde_json::Value::Null);
    assert_names(&load_err(d.path()), "transforms.json", "non-finite");
}

#[test]
fn singular_pose() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][0]["transform_matrix"][2] = serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert_names(&load_err(d.path()), "transforms.json", "singular");
}

#[test]
fn zero_size_camera() {
    let d = valid_dataset();
    edit_json(d.path(), |v| {
        v["frames"][0]["w"] = 0.into();
        v["frames"][0]["h"] = 0.into();
    });
    assert_names(&load_err(d.path()), "transforms.json", "0×0");
}

#[test]
fn absurd_camera_values() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][1]["w"] = 1e12.into());
    assert_names(&load_err(d.path()), "transforms.json", "1000000000000×");
    for angle in [std::f64::consts::PI, 4.0, -0.5] {
        let d = valid_dataset();
        edit_json(d.path(), |v| {
            let f = &mut v["frames"][0];
            f.as_object_mut().unwrap().remove("fl_x");
            f.as_object_mut().unwrap().remove("fl_y");
            f["camera_angle_x"] = angle.into();
        });
        assert_names(&load_err(d.path()), "transforms.json", "not a field of view");
    }
    for scale in [0.0, -1.0] {
        let d = valid_dataset();
        edit_json(d.path(), |v| v["integer_depth_scale"] = scale.into());
        assert_names(&load_err(d.path()), "transforms.json", "must be positive");
    }
}

#[test]
fn downscale_out_of_range() {
    let d = valid_dataset();
    let err = |k: u32| match data::load(d.path(), &LoadOptions { downscale: k, ..Default::default() }) {
        Ok(_) => panic!("downscale {k} should fail"),
        Err(e) => e.to_string(),
    };
    assert_names(&err(0), d.path().to_str().unwrap(), "at least 1");
    // 24 × 16 images: 16 is the largest factor that leaves a pixel.
    assert_names(&err(17), "0000.png", "use at most 16");
    assert!(data::load(d.path(), &LoadOptions { downscale: 16, ..Default::default() }).is_ok());
}

#[test]
fn image_size_disagrees_with_camera() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][2]["w"] = 100.into());
    assert_names(&load_err(d.path()), "0002.png", "its camera");
}

#[test]
fn empty_scene() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"] = serde_json::json!([]));
    assert_names(&load_err(d.path()), d.path().to_str().unwrap(), "no frames");
}

#[test]
fn unknown_format() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("notes.txt"), "hello").unwrap();
    assert_names(&load_err(d.path()), d.path().to_str().unwrap(), "unknown scene format");
    assert_names(&load_err(&d.path().join("nope")), "nope", "no such file");
}

/// A MonoSDF dataset of 3 frames.
fn valid_monosdf() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    data::formats::idr_npz::write(&small_scene(3, 24, 16), dir.path()).unwrap();
    dir
}

#[test]
fn truncated_npz() {
    let d = valid_monosdf();
    let p = d.path().join("cameras.npz");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    assert_names(&load_err(d.path()), "cameras.npz", "npz");
}

#[test]
fn camera_and_image_counts_differ() {
    let d = valid_monosdf();
    std::fs::remove_file(d.path().join("000002_rgb.png")).unwrap();
    assert_names(&load_err(d.path()), "cameras.npz", "3 cameras");
}

#[test]
fn truncated_npy_cue() {
    let d = valid_monosdf();
    let p = d.path().join("000001_depth.npy");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    assert_names(&load_err(d.path()), "000001_depth.npy", "truncated");
}

#[test]
fn principal_point_outside_the_image() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][0]["cx"] = (-5000.0).into());
    assert_names(&load_err(d.path()), "transforms.json", "(cx, cy) = (-5000, 7.8) lies outside the 24×16 image");
}

#[test]
fn distortion_beyond_what_a_lens_does() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["frames"][1]["k1"] = 1e6.into());
    assert_names(&load_err(d.path()), "transforms.json", "k1 1000000");
    assert_names(&load_err(d.path()), "frame 0001", "beyond what a lens does");
    // COLMAP's OPENCV model.
    let dir = tempfile::tempdir().unwrap();
    data::formats::colmap::write(&small_scene(3, 24, 16), dir.path()).unwrap();
    let cameras = dir.path().join("sparse/0/cameras.txt");
    std::fs::write(&cameras, "1 OPENCV 24 16 40 41 12.3 7.8 1000000 0 0 0\n").unwrap();
    assert_names(&load_err(dir.path()), "cameras.txt", "beyond what a lens does");
    std::fs::write(&cameras, "1 OPENCV 24 16 40 41 12.3 7.8 -0.05 0.01 0.001 0\n").unwrap();
    assert!(data::load(dir.path(), &LoadOptions::default()).is_ok(), "a real lens is read");
}

#[test]
fn aabb_scale_absurd_for_the_cameras() {
    let d = valid_dataset();
    edit_json(d.path(), |v| v["aabb_scale"] = 1e30.into());
    assert_names(&load_err(d.path()), "transforms.json", "'aabb_scale' = 1000000000000000000000000000000");
    assert_names(&load_err(d.path()), "transforms.json", "instant-ngp takes 1 to 128");
    edit_json(d.path(), |v| v["aabb_scale"] = 1e-30.into());
    assert_names(&load_err(d.path()), "transforms.json", "absurdly small for cameras");
    edit_json(d.path(), |v| v["aabb_scale"] = 16.into());
    let s = data::load(d.path(), &LoadOptions::default()).unwrap();
    assert_eq!(s.aabb_scale, Some(16.0));
}

#[test]
fn camera_models_the_loader_does_not_implement() {
    for (model, whose) in [("FISHEYE624", "the file"), ("EQUIRECTANGULAR", "the file"), ("FOV", "frame 2")] {
        let d = valid_dataset();
        edit_json(d.path(), |v| {
            if whose == "the file" {
                v["camera_model"] = model.into();
            } else {
                v["frames"][2]["camera_model"] = model.into();
            }
        });
        let e = load_err(d.path());
        assert_names(&e, "transforms.json", &format!("{whose}: 'camera_model' {model} is not supported"));
        assert!(e.contains("PINHOLE, SIMPLE_PINHOLE, OPENCV"), "{e}");
    }
    let d = valid_dataset();
    edit_json(d.path(), |v| v["camera_model"] = "OPENCV".into());
    assert!(data::load(d.path(), &LoadOptions::default()).is_ok());
}

#[test]
fn a_byte_order_mark_before_the_json_is_accepted() {
    let d = valid_dataset();
    let p = d.path().join("transforms.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, format!("\u{feff}{text}")).unwrap();
    assert_eq!(data::load(d.path(), &LoadOptions::default()).unwrap().frames.len(), 3);
}

#[test]
fn scale_mats_that_differ_between_frames() {
    let d = valid_monosdf();
    let p = d.path().join("cameras.npz");
    let mut arrays: Vec<(String, data::npy::NpyArray)> = data::npy::read_npz(&p).unwrap().into_iter().collect();
    for (name, a) in &mut arrays {
        if name == "scale_mat_2" {
            let mut v = a.to_f64();
            v[0] *= 1.5;
            *a = data::npy::NpyArray::f64(a.shape.clone(), v);
        }
    }
    data::npy::write_npz(&p, &arrays).unwrap();
    assert_names(&load_err(d.path()), "cameras.npz", "scale_mat_2 differs from scale_mat_0");
    // The same matrix for every frame is read.
    let d = valid_monosdf();
    assert!(data::load(d.path(), &LoadOptions::default()).is_ok());
}

/// Replaces a depth PNG by an 8-bit one of the same size (a preview saved in its place).
fn write_8bit_png(path: &Path) {
    let (w, h) = data::image::image_size(path).unwrap();
    image::save_buffer(path, &vec![100u8; (w * h) as usize], w, h, image::ExtendedColorType::L8).unwrap();
}

#[test]
fn eight_bit_depth_pngs_in_the_rgbd_loaders() {
    // 7-Scenes frames.
    let d = tempfile::tempdir().unwrap();
    data::formats::rgbd_frames::write(&small_scene(3, 24, 16), d.path()).unwrap();
    let depth = d.path().join("rgbd-frames/frame-000001.depth.png");
    assert!(depth.is_file());
    write_8bit_png(&depth);
    assert_names(&load_err(d.path()), "frame-000001.depth.png", "depth image is 8-bit");
    // Refused by inspect too, which does not decode the pixels.
    let inspect = LoadOptions { decode: false, ..Default::default() };
    let e = data::load(d.path(), &inspect).unwrap_err().to_string();
    assert_names(&e, "frame-000001.depth.png", "16-bit integers (millimetres");
    // Neural RGB-D (one focal length, the principal point at the centre).
    let d = tempfile::tempdir().unwrap();
    let mut scene = small_scene(3, 24, 16);
    scene.frames.iter_mut().for_each(|f| f.intrinsics = geom::Intrinsics::pinhole(40.0, 40.0, 12.0, 8.0, 24, 16));
    data::formats::neural_rgbd::write(&scene, d.path()).unwrap();
    write_8bit_png(&d.path().join("depth/depth2.png"));
    assert_names(&load_err(d.path()), "depth2.png", "depth image is 8-bit");
}

#[test]
fn depth_map_of_another_size_than_its_image_is_named_at_the_files_sizes() {
    let d = valid_dataset();
    let p = d.path().join("depth/0001.png");
    std::fs::write(&p, data::image::depth_to_png(12, 8, &[2000u16; 96])).unwrap();
    // Refused where the pixels are used, at the files' sizes even when downscaled.
    for k in [1, 2] {
        let e = match data::load(d.path(), &LoadOptions { downscale: k, ..Default::default() }) {
            Ok(_) => panic!("a depth map of the wrong size must be refused"),
            Err(e) => e.to_string(),
        };
        assert_names(&e, "0001.png", "depth map is 12×8 but the image of frame 0001 is 24×16");
    }
}
