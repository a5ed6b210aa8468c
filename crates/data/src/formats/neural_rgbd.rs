//! Neural RGB-D scenes: `images/img0.png …`, `depth/depth0.png …` (16-bit millimetres,
//! 0 = invalid), `poses.txt` (one 4×4 camera-to-world matrix per image, four lines each,
//! OpenGL camera axes) and `focal.txt` (one focal length in pixels, the principal point at
//! the image centre).
//!
//! `poses.txt` is preferred; `trainval_poses.txt` is read when it is the only pose file.
//! Images named `imgN` take pose N, so a missing image does not shift the poses of the
//! others; other names take poses in natural order. The release marks frames without a
//! pose by writing `nan`/`inf` into their matrix: such frames are skipped with a warning.
//!
//! ```no_run
//! let scene = data::formats::neural_rgbd::read(std::path::Path::new("breakfast_room"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::{check_decoded, depths_in_mm, mat4_text, mm_png_depth, single_camera, warn_missing_depth};
use super::{
    check_intrinsics, list_images, parse_mat4_rows, parse_numbers, pose_from_c2w, read_numbers, warn_invalid_poses,
};
use crate::error::{self, DataError, Result};
use crate::image::depth_to_png;
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use std::path::Path;

const POSE_FILES: [&str; 2] = ["poses.txt", "trainval_poses.txt"];

/// True for a folder with `focal.txt`, `images/` and `poses.txt` (or `trainval_poses.txt`).
pub fn detect(path: &Path) -> bool {
    path.is_dir()
        && path.join("focal.txt").is_file()
        && path.join("images").is_dir()
        && POSE_FILES.iter().any(|f| path.join(f).is_file())
}

/// Reads the described scene: one frame per image with a valid pose, in natural order.
pub fn read(path: &Path) -> Result<Scene> {
    let mut scene = Scene::empty(Format::NeuralRgbd, path.to_path_buf(), Convention::OpenGl);

    let images_dir = path.join("images");
    let images = list_images(&images_dir)?;
    if images.is_empty() {
        return Err(DataError::invalid(&images_dir, "holds no PNG or JPEG images"));
    }

    let Some(poses_file) = POSE_FILES.iter().map(|f| path.join(f)).find(|p| p.is_file()) else {
        return Err(DataError::invalid(
            path.join(POSE_FILES[0]),
            "not found (nor trainval_poses.txt); every image needs a pose",
        ));
    };
    if !poses_file.ends_with(POSE_FILES[0]) {
        scene.warnings.push(format!("{}: no poses.txt; using trainval_poses.txt", path.display()));
    }
    let poses = read_poses(&poses_file)?;

    let focal_file = path.join("focal.txt");
    let focal = read_focal(&focal_file)?;
    let (width, height) = crate::image::image_size(&images[0].1)?;
    // The principal point is the image centre in the continuous sense (W/2 in this
    // project's pixel-centre-at-half-integer coordinates), which is where the release
    // renders and calibrates it.
    let k = Intrinsics::pinhole(focal, focal, 0.5 * width as f64, 0.5 * height as f64, width, height);
    check_intrinsics(&k, &focal_file, &images[0].0)?;

    // Images named imgN take pose N; anything else takes poses in order.
    let numbered: Option<Vec<usize>> = images.iter().map(|(stem, _)| image_number(stem)).collect();
    let pose_index = numbered.unwrap_or_else(|| (0..images.len()).collect());
    let needed = pose_index.iter().max().map_or(0, |m| m + 1);
    if needed > poses.len() {
        return Err(DataError::invalid(
            &poses_file,
            format!(
                "holds {} poses (4×4 matrices, 4 lines each) but images/ holds {} images, which need {needed}; \
                 every image needs a pose, in image order",
                poses.len(),
                images.len()
            ),
        ));
    }
    if poses.len() > needed {
        scene.warnings.push(format!(
            "{}: holds {} poses but the images use only {needed}; the rest are ignored",
            poses_file.display(),
            poses.len()
        ));
    }

    let depth_dir = path.join("depth");
    let has_depth = depth_dir.is_dir();
    let mut skipped = Vec::new();
    let mut without_depth = Vec::new();
    for ((stem, image_path), &idx) in images.iter().zip(&pose_index) {
        let (line, values) = &poses[idx];
        if values.iter().any(|v| !v.is_finite()) {
            skipped.push(stem.clone());
            continue;
        }
        let what = format!("{stem} (pose {}, line {line})", idx + 1);
        let m = parse_mat4_rows(values, &poses_file, &what)?;
        let pose = pose_from_c2w(m, Convention::OpenGl, &poses_file, &what)?;
        let depth = if has_depth {
            let depth_path = depth_dir.join(format!("{}.png", depth_stem(stem)));
            if depth_path.is_file() {
                Some(mm_png_depth(depth_path))
            } else {
                without_depth.push(stem.clone());
                None
            }
        } else {
            None
        };
        scene.frames.push(Frame::train(stem.clone(), image_path.clone(), k, pose, depth));
    }
    if scene.frames.is_empty() {
        return Err(DataError::invalid(
            &poses_file,
            format!("every pose is invalid (contains nan or inf), so no frame can be used; {} frames", images.len()),
        ));
    }
    warn_invalid_poses(&mut scene, &poses_file, &skipped);
    warn_missing_depth(&mut scene, &depth_dir, "NAME.png", &without_depth);
    Ok(scene)
}

/// Writes a decoded scene in the Neural RGB-D layout (`images/imgN.png`, `depth/depthN.png`,
/// `poses.txt`, `focal.txt`), frames numbered in order. The format stores one camera with
/// equal focal lengths, the principal point at the centre and no distortion; depth is
/// written in millimetres, taking the scene's world units as metres.
pub fn write(scene: &Scene, dir: &Path) -> Result<()> {
    const FORMAT: &str = "Neural RGB-D";
    check_decoded(scene, dir, FORMAT)?;
    let k = single_camera(scene, dir, FORMAT)?;
    let centred = (k.cx - 0.5 * k.width as f64).abs() < 1e-6 && (k.cy - 0.5 * k.height as f64).abs() < 1e-6;
    if (k.fx - k.fy).abs() > 1e-9 * k.fx || !centred {
        return Err(DataError::invalid(
            dir,
            format!(
                "cannot write {FORMAT}: it stores one focal length with the principal point at the image centre, \
                 but the camera has fx = {}, fy = {}, cx = {}, cy = {} for {}×{}",
                k.fx, k.fy, k.cx, k.cy, k.width, k.height
            ),
        ));
    }
    let depths = depths_in_mm(scene, dir)?;

    let images_dir = dir.join("images");
    error::create_dir(&images_dir)?;
    let depth_dir = dir.join("depth");
    if depths.iter().any(Option::is_some) {
        error::create_dir(&depth_dir)?;
    }
    let mut poses = String::new();
    for (i, f) in scene.frames.iter().enumerate() {
        error::write_file(&images_dir.join(format!("img{i}.png")), &scene.images[i].to_png())?;
        if let Some(mm) = &depths[i] {
            error::write_file(&depth_dir.join(format!("depth{i}.png")), &depth_to_png(k.width, k.height, mm))?;
        }
        poses.push_str(&mat4_text(f.pose.to_c2w(Convention::OpenGl)));
    }
    error::write_file(&dir.join("focal.txt"), format!("{}\n", k.fx).as_bytes())?;
    error::write_file(&dir.join(POSE_FILES[0]), poses.as_bytes())
}

/// N of an image named `imgN`.
fn image_number(stem: &str) -> Option<usize> {
    let digits = stem.strip_prefix("img")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// The depth file stem of an image: `imgN` → `depthN`, anything else unchanged.
fn depth_stem(stem: &str) -> String {
    match image_number(stem) {
        Some(_) => format!("depth{}", &stem[3..]),
        None => stem.to_string(),
    }
}

/// The matrices of a pose file, each with the line it starts on. Non-finite values are kept:
/// they mark invalid frames.
fn read_poses(path: &Path) -> Result<Vec<(usize, Vec<f64>)>> {
    let text = error::read_text(path)?;
    let mut poses: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut total = 0usize;
    for (i, line) in text.lines().enumerate() {
        for v in parse_numbers(line, path, i + 1)? {
            match poses.last_mut() {
                Some((_, m)) if m.len() < 16 => m.push(v),
                _ => poses.push((i + 1, vec![v])),
            }
            total += 1;
        }
    }
    if poses.last().is_some_and(|(_, m)| m.len() != 16) {
        return Err(DataError::invalid(
            path,
            format!("holds {total} numbers, not a whole number of 4×4 matrices (16 numbers, 4 lines, per frame)"),
        ));
    }
    Ok(poses)
}

fn read_focal(path: &Path) -> Result<f64> {
    let v = read_numbers(path)?;
    match v.as_slice() {
        [f] if f.is_finite() && *f > 0.0 => Ok(*f),
        [f] => Err(DataError::invalid(path, format!("focal length {f} is not a positive number of pixels"))),
        _ => Err(DataError::invalid(
            path,
            format!("expected a single focal length in pixels, found {} numbers", v.len()),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::scene::{DepthEncoding, DepthKind};

    fn write_scene(dir: &Path, n: usize, with_depth: bool) -> Scene {
        let names: Vec<String> = (0..n).map(|i| format!("img{i}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let k = Intrinsics::pinhole(27.5, 27.5, 0.5 * W as f64, 0.5 * H as f64, W, H);
        let scene = decoded_scene(Format::NeuralRgbd, &names, k, with_depth);
        write(&scene, dir).expect("write");
        scene
    }

    #[test]
    fn round_trip() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 4, true);
        assert!(detect(tmp.path()));
        assert!(!super::super::colmap::detect(tmp.path()));
        assert!(!super::super::rgbd_frames::detect(tmp.path()));
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.format, Format::NeuralRgbd);
        assert_eq!(back.source_convention, Convention::OpenGl);
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        assert_same_cameras(&scene, &back);
        assert_same_pixels(&scene, &back);
        for (i, f) in back.frames.iter().enumerate() {
            assert_eq!(f.image_path, tmp.path().join("images").join(format!("img{i}.png")));
            let depth = f.depth.as_ref().expect("depth");
            assert_eq!(depth.path, tmp.path().join("depth").join(format!("depth{i}.png")));
            assert_eq!(depth.encoding, DepthEncoding::Png16 { world_per_unit: 0.001 });
            assert_eq!(depth.kind, DepthKind::Metric);
        }
    }

    #[test]
    fn poses_are_opengl_on_disk() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 1, false);
        let text = std::fs::read_to_string(tmp.path().join("poses.txt")).unwrap();
        let v = parse_numbers(&text, Path::new("poses.txt"), 1).unwrap();
        // OpenGL cameras look along their −z column (the third column of the first three rows).
        let look = -glam::DVec3::new(v[2], v[6], v[10]);
        assert!((look - scene.frames[0].pose.forward()).length() < 1e-12);
    }

    #[test]
    fn images_are_sorted_naturally_and_numbered() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 12, false);
        assert!(!tmp.path().join("depth").exists(), "no depth folder without depths");
        // img3 removed: img4 must still get pose 4, not pose 3.
        std::fs::remove_file(tmp.path().join("images").join("img3.png")).unwrap();
        let back = read(tmp.path()).expect("read");
        let got: Vec<&str> = back.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(got, ["img0", "img1", "img2", "img4", "img5", "img6", "img7", "img8", "img9", "img10", "img11"]);
        assert!((back.frames[3].pose.center() - scene.frames[4].pose.center()).length() < 1e-9);
        assert!(back.frames.iter().all(|f| f.depth.is_none()));
    }

    #[test]
    fn invalid_poses_are_skipped_with_a_warning() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 3, true);
        let poses = tmp.path().join("poses.txt");
        let text = std::fs::read_to_string(&poses).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        for line in &mut lines[4..8] {
            *line = "nan nan nan nan".to_string();
        }
        std::fs::write(&poses, lines.join("\n")).unwrap();
        let back = read(tmp.path()).expect("read");
        let got: Vec<&str> = back.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(got, ["img0", "img2"]);
        assert!((back.frames[1].pose.center() - scene.frames[2].pose.center()).length() < 1e-9);
        assert_eq!(back.warnings.len(), 1);
        assert!(back.warnings[0].contains("img1") && back.warnings[0].contains("poses.txt"), "{:?}", back.warnings);

        let all_bad: String = (0..12).map(|_| "-inf nan nan nan\n").collect();
        std::fs::write(&poses, all_bad).unwrap();
        let err = read(tmp.path()).expect_err("all poses invalid").to_string();
        assert!(err.contains("poses.txt") && err.contains("every pose is invalid"), "{err}");
    }

    #[test]
    fn fewer_poses_than_images_names_poses_txt() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(tmp.path(), 3, false);
        let poses = tmp.path().join("poses.txt");
        let text = std::fs::read_to_string(&poses).unwrap();
        let two: Vec<&str> = text.lines().take(8).collect();
        std::fs::write(&poses, two.join("\n")).unwrap();
        let err = read(tmp.path()).expect_err("too few poses").to_string();
        assert!(err.contains("poses.txt") && err.contains("holds 2 poses") && err.contains("3 images"), "{err}");

        std::fs::write(&poses, "1 0 0 0\n0 1 0 0\n0 0 1\n").unwrap();
        let err = read(tmp.path()).expect_err("ragged poses").to_string();
        assert!(err.contains("poses.txt") && err.contains("11 numbers"), "{err}");
    }

    #[test]
    fn trainval_poses_are_a_fallback_and_focal_is_checked() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 2, false);
        std::fs::rename(tmp.path().join("poses.txt"), tmp.path().join("trainval_poses.txt")).unwrap();
        assert!(detect(tmp.path()));
        let back = read(tmp.path()).expect("read");
        assert_same_cameras(&scene, &back);
        assert!(back.warnings.iter().any(|w| w.contains("trainval_poses.txt")));
        std::fs::write(tmp.path().join("focal.txt"), "-3\n").unwrap();
        let err = read(tmp.path()).expect_err("bad focal").to_string();
        assert!(err.contains("focal.txt") && err.contains("positive"), "{err}");
    }

    #[test]
    fn writer_needs_a_centred_square_pixel_camera() {
        let tmp = tempfile::tempdir().unwrap();
        let k = Intrinsics::pinhole(27.5, 28.0, 16.0, 12.0, W, H);
        let scene = decoded_scene(Format::NeuralRgbd, &["img0"], k, false);
        let err = write(&scene, tmp.path()).expect_err("fx != fy").to_string();
        assert!(err.contains("one focal length"), "{err}");
        assert!(!tmp.path().join("images").exists());
    }
}
