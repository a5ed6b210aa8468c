use super::*;
use crate::formats::fixtures::*;

/// Names in natural order (cam_2 before cam_10), the order the reader sorts into.
const NAMES: [&str; 4] = ["cam_1", "cam_2", "cam_10", "cam_11"];

fn distorted() -> Intrinsics {
    let mut k = Intrinsics::pinhole(30.5, 31.0, 15.75, 12.5, W, H);
    k.distortion = Distortion { k1: -0.12, k2: 0.03, p1: 1e-3, p2: -2e-3, k3: 0.0 };
    k
}

/// Two undistorted frames and two sharing an OPENCV camera, with a few sparse points.
fn sample() -> Scene {
    let mut scene = decoded_scene(Format::Colmap, &NAMES, Intrinsics::pinhole(28.0, 29.0, 16.0, 12.0, W, H), false);
    for f in &mut scene.frames[2..] {
        f.intrinsics = distorted();
    }
    scene.points = vec![DVec3::new(0.1, 0.2, 0.3), DVec3::new(-1.5, 2.25, 0.0)];
    scene
}

/// (id, model id, width, height, params) as cameras.bin stores them.
type CameraRecord = (u32, u32, u64, u64, Vec<f64>);
/// (id, quaternion wxyz, translation, camera id, name) as images.bin stores them.
type ImageRecord = (u32, [f64; 4], [f64; 3], u32, String);

fn camera_bin(cams: &[CameraRecord]) -> Vec<u8> {
    let mut b = (cams.len() as u64).to_le_bytes().to_vec();
    for (id, model, w, h, params) in cams {
        b.extend(id.to_le_bytes());
        b.extend(model.to_le_bytes());
        b.extend(w.to_le_bytes());
        b.extend(h.to_le_bytes());
        params.iter().for_each(|p| b.extend(p.to_le_bytes()));
    }
    b
}

/// images.bin for (id, q, t, camera id, name); each image gets two 2D points.
fn images_bin(images: &[ImageRecord]) -> Vec<u8> {
    let mut b = (images.len() as u64).to_le_bytes().to_vec();
    for (id, q, t, cam, name) in images {
        b.extend(id.to_le_bytes());
        q.iter().chain(t).for_each(|v| b.extend(v.to_le_bytes()));
        b.extend(cam.to_le_bytes());
        b.extend(name.as_bytes());
        b.push(0);
        b.extend(2u64.to_le_bytes());
        for j in 0..2i64 {
            b.extend((j as f64 * 3.5).to_le_bytes());
            b.extend(7.25f64.to_le_bytes());
            b.extend((j - 1).to_le_bytes());
        }
    }
    b
}

fn points_bin(points: &[DVec3]) -> Vec<u8> {
    let mut b = (points.len() as u64).to_le_bytes().to_vec();
    for (i, p) in points.iter().enumerate() {
        b.extend((i as u64 + 1).to_le_bytes());
        p.to_array().iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend([10u8, 20, 30]);
        b.extend(0.5f64.to_le_bytes());
        b.extend(3u64.to_le_bytes());
        for j in 0..3i32 {
            b.extend((j + 1).to_le_bytes());
            b.extend((j * 5).to_le_bytes());
        }
    }
    b
}

/// The image records COLMAP would store for the frames of `scene`, camera `camera_of(i)`.
fn image_records(scene: &Scene, camera_of: impl Fn(usize) -> u32) -> Vec<ImageRecord> {
    scene
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let (r, t) = f.pose.to_w2c();
            let q = DQuat::from_mat3(&r);
            (i as u32 + 1, [q.w, q.x, q.y, q.z], t.to_array(), camera_of(i), format!("{}.png", f.name))
        })
        .collect()
}

fn write_bin(dir: &Path, cameras: &[u8], images: &[u8], points: Option<&[u8]>) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("cameras.bin"), cameras).unwrap();
    std::fs::write(dir.join("images.bin"), images).unwrap();
    if let Some(p) = points {
        std::fs::write(dir.join("points3D.bin"), p).unwrap();
    }
}

#[test]
fn text_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = sample();
    write(&scene, tmp.path()).expect("write");
    let model = tmp.path().join("sparse").join("0");
    assert!(detect(tmp.path()) && detect(&model) && detect(&model.join("images.txt")));
    assert!(!detect(&tmp.path().join("images")));
    assert!(!super::super::neural_rgbd::detect(tmp.path()));
    assert!(!super::super::rgbd_frames::detect(tmp.path()));
    let cameras = std::fs::read_to_string(model.join("cameras.txt")).unwrap();
    assert_eq!(cameras.lines().filter(|l| !l.starts_with('#')).count(), 2, "identical cameras are shared:\n{cameras}");
    assert!(cameras.contains(" PINHOLE ") && cameras.contains(" OPENCV "));

    for path in [tmp.path().to_path_buf(), model.clone()] {
        let back = read(&path).expect("read");
        assert_eq!(back.format, Format::Colmap);
        assert_eq!(back.source_convention, Convention::OpenCv);
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        assert_same_cameras(&scene, &back);
        assert_same_pixels(&scene, &back);
        assert_eq!(back.points, scene.points);
        for f in &back.frames {
            assert_eq!(f.image_path, tmp.path().join("images").join(format!("{}.png", f.name)));
            assert!(f.depth.is_none());
        }
    }
}

#[test]
fn binary_model_matches_text() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = sample();
    let (k0, k1) = (scene.frames[0].intrinsics, distorted());
    let d = k1.distortion;
    let cameras = camera_bin(&[
        (1, 1, W as u64, H as u64, vec![k0.fx, k0.fy, k0.cx, k0.cy]),
        (7, 4, W as u64, H as u64, vec![k1.fx, k1.fy, k1.cx, k1.cy, d.k1, d.k2, d.p1, d.p2]),
    ]);
    // Stored out of name order: the reader sorts.
    let mut records = image_records(&scene, |i| if i < 2 { 1 } else { 7 });
    records.reverse();
    let model = tmp.path().join("colmap").join("sparse").join("0");
    write_bin(&model, &cameras, &images_bin(&records), Some(&points_bin(&scene.points)));
    assert!(detect(tmp.path()));
    let back = read(tmp.path()).expect("read binary");
    assert_same_cameras(&scene, &back);
    assert_eq!(back.points, scene.points);
    // No images/ anywhere: the path falls back to the given folder's images/, with a warning.
    assert_eq!(back.frames[0].image_path, tmp.path().join("images").join("cam_1.png"));
    assert_eq!(back.warnings.len(), 1, "{:?}", back.warnings);
    assert!(back.warnings[0].contains("no images/ folder"), "{:?}", back.warnings);
    std::fs::create_dir(tmp.path().join("images")).unwrap();
    assert!(read(tmp.path()).expect("read binary").warnings.is_empty());

    // Beside a text model the binary one wins, with a warning.
    write(&scene, &tmp.path().join("unused")).expect("write text");
    for part in ["cameras", "images", "points3D"] {
        std::fs::copy(
            tmp.path().join("unused/sparse/0").join(format!("{part}.txt")),
            model.join(format!("{part}.txt")),
        )
        .unwrap();
    }
    std::fs::write(model.join("cameras.txt"), "1 PINHOLE 32 24 1 1 1 1\n7 PINHOLE 32 24 1 1 1 1\n").unwrap();
    let back = read(&model).expect("read mixed");
    assert_same_cameras(&scene, &back);
    assert!(back.warnings.iter().any(|w| w.contains("both .bin and .txt")), "{:?}", back.warnings);
}

#[test]
fn fisheye_cameras_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let k = Intrinsics {
        fisheye: Some(Fisheye { k1: -0.03, k2: 0.004, k3: -1e-3, k4: 0.0 }),
        ..Intrinsics::pinhole(28.0, 29.0, 16.0, 12.0, W, H)
    };
    let scene = decoded_scene(Format::Colmap, &NAMES[..2], k, false);
    write(&scene, tmp.path()).expect("write");
    let cameras = std::fs::read_to_string(tmp.path().join("sparse/0/cameras.txt")).unwrap();
    assert!(cameras.contains(" OPENCV_FISHEYE 32 24 28 29 16 12 -0.03 0.004 -0.001 0\n"), "{cameras}");
    assert_same_cameras(&scene, &read(tmp.path()).expect("read"));
}

#[test]
fn every_supported_camera_model_parses() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |fx: f64, fy: f64, cx: f64, cy: f64, k1: f64, k2: f64, p1: f64, p2: f64| {
        let mut k = Intrinsics::pinhole(fx, fy, cx, cy, 640, 480);
        k.distortion = Distortion { k1, k2, p1, p2, k3: 0.0 };
        k
    };
    let fisheye = Intrinsics {
        fisheye: Some(Fisheye { k1: -0.03, k2: 0.004, k3: -1e-3, k4: 2e-4 }),
        ..Intrinsics::pinhole(506.0, 507.0, 325.0, 245.0, 640, 480)
    };
    let cases: [(u32, Vec<f64>, Intrinsics); 6] = [
        (0, vec![500.0, 320.0, 240.0], p(500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0)),
        (1, vec![500.0, 510.0, 321.0, 241.0], p(500.0, 510.0, 321.0, 241.0, 0.0, 0.0, 0.0, 0.0)),
        (2, vec![502.0, 322.0, 242.0, -0.1], p(502.0, 502.0, 322.0, 242.0, -0.1, 0.0, 0.0, 0.0)),
        (3, vec![503.0, 323.0, 243.0, -0.2, 0.05], p(503.0, 503.0, 323.0, 243.0, -0.2, 0.05, 0.0, 0.0)),
        (
            4,
            vec![504.0, 505.0, 324.0, 244.0, -0.3, 0.06, 1e-3, -1e-3],
            p(504.0, 505.0, 324.0, 244.0, -0.3, 0.06, 1e-3, -1e-3),
        ),
        (5, vec![506.0, 507.0, 325.0, 245.0, -0.03, 0.004, -1e-3, 2e-4], fisheye),
    ];
    let cams: Vec<_> = cases.iter().map(|(m, params, _)| (m + 1, *m, 640, 480, params.clone())).collect();
    // COLMAP's identity rotation with translation t puts the camera centre at −t.
    let images: Vec<_> =
        (0..6u32).map(|i| (i + 1, [1.0, 0.0, 0.0, 0.0], [i as f64, 0.5, -2.0], i + 1, format!("im{i}.jpg"))).collect();
    write_bin(tmp.path(), &camera_bin(&cams), &images_bin(&images), None);
    let back = read(tmp.path()).expect("read");
    assert_eq!(back.frames.len(), 6);
    assert!(back.points.is_empty());
    assert!(back.warnings.iter().any(|w| w.contains("no points3D")), "{:?}", back.warnings);
    for (i, f) in back.frames.iter().enumerate() {
        assert_eq!(f.name, format!("im{i}"));
        assert_eq!(f.intrinsics, cases[i].2, "model {}", CAMERA_MODELS[i].0);
        assert!((f.pose.center() - DVec3::new(-(i as f64), -0.5, 2.0)).length() < 1e-12);
    }

    // The same cameras as text, one per model name.
    let text: String = cases
        .iter()
        .map(|(m, params, _)| {
            let ps: Vec<String> = params.iter().map(f64::to_string).collect();
            format!("{} {} 640 480 {}\n", m + 1, CAMERA_MODELS[*m as usize].0, ps.join(" "))
        })
        .collect();
    let path = tmp.path().join("cameras.txt");
    std::fs::write(&path, text).unwrap();
    let cams = read_cameras_text(&path).expect("text cameras");
    for (i, (_, _, k)) in cases.iter().enumerate() {
        assert_eq!(cams[&(i as u64 + 1)], *k);
    }
}

#[test]
fn unsupported_models_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let images = images_bin(&[(1, [1.0, 0.0, 0.0, 0.0], [0.0; 3], 1, "a.png".to_string())]);
    write_bin(tmp.path(), &camera_bin(&[(1, 7, 640, 480, vec![500.0, 500.0, 320.0, 240.0, 0.9])]), &images, None);
    let err = read(tmp.path()).expect_err("FOV model").to_string();
    assert!(err.contains("cameras.bin") && err.contains("FOV") && err.contains("not supported"), "{err}");

    write_bin(tmp.path(), &camera_bin(&[(1, 99, 640, 480, vec![])]), &images, None);
    let err = read(tmp.path()).expect_err("unknown id").to_string();
    assert!(err.contains("cameras.bin") && err.contains("model id 99"), "{err}");

    let path = tmp.path().join("cameras.txt");
    std::fs::write(&path, "# comment\n1 FULL_OPENCV 640 480 1 1 1 1 0 0 0 0 0 0 0 0\n").unwrap();
    let err = read_cameras_text(&path).expect_err("full opencv").to_string();
    assert!(err.contains("cameras.txt") && err.contains("line 2") && err.contains("FULL_OPENCV"), "{err}");
    std::fs::write(&path, "1 PINHOLE 640 480 500 500 320\n").unwrap();
    let err = read_cameras_text(&path).expect_err("short params").to_string();
    assert!(err.contains("takes 4 parameters, found 3"), "{err}");
}

#[test]
fn truncated_binary_files_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = sample();
    let k = scene.frames[0].intrinsics;
    let cameras = camera_bin(&[(1, 1, W as u64, H as u64, vec![k.fx, k.fy, k.cx, k.cy])]);
    let images = images_bin(&image_records(&scene, |_| 1));
    // Cut inside the last image's 2D points, then inside its name, then inside the count.
    for cut in [images.len() - 10, images.len() - 2 * 24 - 8 - 3, 5] {
        write_bin(tmp.path(), &cameras, &images[..cut], None);
        let err = read(tmp.path()).expect_err("truncated").to_string();
        assert!(err.contains("images.bin") && err.contains("truncated"), "{err}");
        if cut > 8 {
            assert!(err.contains("image 4 of 4"), "{err}");
        }
    }
    write_bin(tmp.path(), &cameras[..cameras.len() - 1], &images, None);
    let err = read(tmp.path()).expect_err("truncated cameras").to_string();
    assert!(err.contains("cameras.bin") && err.contains("camera 1 of 1"), "{err}");
    // A point count far beyond the file must not allocate or read out of bounds.
    let mut points = points_bin(&scene.points);
    points[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    write_bin(tmp.path(), &cameras, &images, Some(&points));
    let err = read(tmp.path()).expect_err("bad point count").to_string();
    assert!(err.contains("points3D.bin") && err.contains("point 3 of"), "{err}");
}

#[test]
fn bad_text_models_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    write(&sample(), tmp.path()).expect("write");
    let model = tmp.path().join("sparse").join("0");
    let images = model.join("images.txt");
    let text = std::fs::read_to_string(&images).unwrap();

    // Empty points lines dropped: every second image would vanish without the check.
    let squeezed: String = text.lines().filter(|l| !l.trim().is_empty()).map(|l| format!("{l}\n")).collect();
    std::fs::write(&images, squeezed).unwrap();
    let err = read(tmp.path()).expect_err("missing points lines").to_string();
    assert!(err.contains("images.txt") && err.contains("2D points of image 'cam_1.png'"), "{err}");

    let unknown_camera = "1 1 0 0 0 0 0 0 9 cam_1.png\n\n";
    std::fs::write(&images, unknown_camera).unwrap();
    let err = read(tmp.path()).expect_err("unknown camera").to_string();
    assert!(err.contains("images.txt") && err.contains("line 1") && err.contains("camera 9"), "{err}");

    std::fs::write(&images, "1 0 0 0 0 0 0 0 1 cam_1.png\n\n").unwrap();
    let err = read(tmp.path()).expect_err("zero quaternion").to_string();
    assert!(err.contains("images.txt") && err.contains("quaternion"), "{err}");

    // Names with spaces survive; the points line may hold points.
    std::fs::write(&images, "# header\n3 1 0 0 0 0.5 0 0 1 my photo.png\n1.5 2.5 -1 3 4 7\n").unwrap();
    let back = read(tmp.path()).expect("spaces");
    assert_eq!(back.frames[0].image_path, tmp.path().join("images").join("my photo.png"));
    assert!((back.frames[0].pose.center() - DVec3::new(-0.5, 0.0, 0.0)).length() < 1e-12);

    std::fs::write(&images, "# nothing\n").unwrap();
    let err = read(tmp.path()).expect_err("no images").to_string();
    assert!(err.contains("images.txt") && err.contains("no registered images"), "{err}");
}

/// Sparse points on an object seen from a ring of cameras: the kind is read from the
/// points' box (cameras outside it: an object), and the box then grows to hold every
/// camera, so that no face of it lies between a camera and the object.
#[test]
fn sparse_point_bounds_hold_the_cameras() {
    let tmp = tempfile::tempdir().unwrap();
    let mut scene = sample();
    let target = DVec3::new(0.1, -0.2, 0.3);
    scene.points = (0..40)
        .map(|i| {
            let a = i as f64 * 0.7;
            target + 0.3 * DVec3::new(a.cos(), a.sin(), ((i % 5) as f64 - 2.0) / 2.0)
        })
        .collect();
    write(&scene, tmp.path()).expect("write");
    let back = crate::load(tmp.path(), &crate::LoadOptions::default()).expect("load");
    assert_eq!(back.kind, crate::SceneKind::Object);
    for f in &back.frames {
        assert!(back.bounds.contains(f.pose.center()), "{:?} outside {:?}", f.pose.center(), back.bounds);
    }
    assert!(back.normalization_source.contains("sparse points") && back.normalization_source.contains("cameras"));
}
