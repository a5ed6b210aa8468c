//! Replica as NICE-SLAM ships it: `results/frameNNNNNN.jpg`, `results/depthNNNNNN.png`
//! (16-bit, 6553.5 units per metre: 0 to 10 m) and `traj.txt` (one line of 16 numbers per
//! frame, the row-major 4×4 camera-to-world matrix, OpenCV axes). Line N (from 0) is the
//! pose of `frameN` (six digits).
//!
//! The folder holds no intrinsics. Replica's newer export has a `cam_params.json`
//! (`{"camera": {"w", "h", "fx", "fy", "cx", "cy", "scale"}}`, `scale` in depth units per
//! metre), looked for in the folder, then its parent (where it sits for a set of scenes);
//! without one, the camera of NICE-SLAM's Replica config is used (1200×680, fx = fy = 600,
//! cx = 599.5, cy = 339.5, depth scale 6553.5) with a warning saying so.
//!
//! Both put pixel centres at integers (cx = 599.5 is the centre of a 1200-pixel row, where
//! Replica's renderer puts the optical axis); this project puts them at half-integers, so
//! 0.5 is added to `cx` and `cy`.
//!
//! ```no_run
//! let scene = data::formats::replica::read(std::path::Path::new("Replica/room0"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::{png16_depth, warn_missing_depth};
use super::{
    check_intrinsics, find_image, json_image_side, json_number, json_required, parse_mat4_rows, parse_numbers,
    pose_from_c2w, read_json_object,
};
use crate::error::{self, DataError, Result};
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use std::path::{Path, PathBuf};

const TRAJECTORY: &str = "traj.txt";
const RESULTS: &str = "results";
const CAM_PARAMS: &str = "cam_params.json";

/// The camera of NICE-SLAM's Replica config: (w, h, fx, fy, cx, cy, depth units per metre),
/// with pixel centres at integers.
const NICE_SLAM_CAMERA: (u32, u32, f64, f64, f64, f64, f64) = (1200, 680, 600.0, 600.0, 599.5, 339.5, 6553.5);

/// True for a folder with `traj.txt` and `results/`.
pub fn detect(path: &Path) -> bool {
    path.is_dir() && path.join(TRAJECTORY).is_file() && path.join(RESULTS).is_dir()
}

/// Reads the described scene: one frame per line of `traj.txt`.
pub fn read(path: &Path) -> Result<Scene> {
    let mut scene = Scene::empty(Format::Replica, path.to_path_buf(), Convention::OpenCv);
    let traj = path.join(TRAJECTORY);
    if !traj.is_file() {
        return Err(DataError::invalid(&traj, "not found; Replica as NICE-SLAM ships it has one pose per line there"));
    }
    let (k, depth_scale, k_source) = camera(path, &mut scene.warnings)?;
    check_intrinsics(&k, &k_source, "frame000000")?;
    let results = path.join(RESULTS);
    let text = error::read_text(&traj)?;
    let mut without_depth = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let index = scene.frames.len();
        let name = format!("frame{index:06}");
        let values = parse_numbers(line, &traj, i + 1)?;
        let what = format!("line {} (frame {name})", i + 1);
        let pose = pose_from_c2w(parse_mat4_rows(&values, &traj, &what)?, Convention::OpenCv, &traj, &what)?;
        let depth_path = results.join(format!("depth{index:06}.png"));
        let depth = if depth_path.is_file() {
            Some(png16_depth(depth_path, 1.0 / depth_scale))
        } else {
            without_depth.push(name.clone());
            None
        };
        let image_path = find_image(&results, &name, "jpg");
        scene.frames.push(Frame::train(name, image_path, k, pose, depth));
    }
    if scene.frames.is_empty() {
        return Err(DataError::invalid(&traj, "holds no pose (one line of 16 numbers per frame)"));
    }
    warn_missing_depth(&mut scene, &results, "depthNNNNNN.png", &without_depth);
    Ok(scene)
}

/// The camera (pixel centres at half-integers), the depth scale (units per metre) and the
/// file the camera comes from: `cam_params.json` in the folder or its parent, else
/// NICE-SLAM's defaults with a warning (naming where `cam_params.json` was looked for).
fn camera(path: &Path, warnings: &mut Vec<String>) -> Result<(Intrinsics, f64, PathBuf)> {
    let candidates: Vec<PathBuf> =
        std::iter::once(path.join(CAM_PARAMS)).chain(path.parent().map(|p| p.join(CAM_PARAMS))).collect();
    let Some(file) = candidates.iter().find(|p| p.is_file()) else {
        let (w, h, fx, fy, cx, cy, scale) = NICE_SLAM_CAMERA;
        warnings.push(format!(
            "{}: no {CAM_PARAMS} here or in the parent folder; using the camera of NICE-SLAM's Replica config \
             ({w}×{h}, fx {fx}, fy {fy}, cx {cx}, cy {cy}, depth scale {scale} per metre)",
            path.display()
        ));
        return Ok((Intrinsics::pinhole(fx, fy, cx + 0.5, cy + 0.5, w, h), scale, path.join(TRAJECTORY)));
    };
    let top = read_json_object(file)?;
    let cam = top
        .get("camera")
        .and_then(|c| c.as_object())
        .ok_or_else(|| DataError::invalid(file, "no 'camera' object (with w, h, fx, fy, cx, cy, scale)"))?;
    let whose = "'camera'";
    let num = |key: &str| json_required(cam, key, file, whose);
    let k = Intrinsics::pinhole(
        num("fx")?,
        num("fy")?,
        num("cx")? + 0.5,
        num("cy")? + 0.5,
        json_image_side(cam, "w", file, whose)?,
        json_image_side(cam, "h", file, whose)?,
    );
    let scale = json_number(cam, "scale", file, whose)?.unwrap_or(NICE_SLAM_CAMERA.6);
    if !(scale > 0.0 && scale.is_finite()) {
        return Err(DataError::invalid(
            file,
            format!("{whose}: 'scale' = {scale} must be positive (depth units per metre)"),
        ));
    }
    Ok((k, scale, file.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::load::load;
    use crate::scene::{DepthEncoding, LoadOptions};

    /// The fixture camera as `cam_params.json` writes it (pixel centres at integers).
    const CAM_JSON: &str =
        r#"{"camera": {"w": 32, "h": 24, "fx": 27.5, "fy": 28.0, "cx": 15.5, "cy": 11.5, "scale": 6553.5}}"#;

    fn camera() -> Intrinsics {
        Intrinsics::pinhole(27.5, 28.0, 16.0, 12.0, W, H)
    }

    /// `n` frames in the NICE-SLAM layout (PNG colour for exact pixels, except frame 0).
    fn sample(dir: &Path, n: usize) -> Scene {
        let names: Vec<String> = (0..n).map(|i| format!("frame{i:06}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let scene = decoded_scene(Format::Replica, &names, camera(), true);
        let mut traj = String::new();
        for (i, f) in scene.frames.iter().enumerate() {
            let ext = if i == 0 { "jpg" } else { "png" };
            write_image(&dir.join(RESULTS).join(format!("frame{i:06}.{ext}")), &scene.images[i]);
            write_depth_png(
                &dir.join(RESULTS).join(format!("depth{i:06}.png")),
                scene.depths[i].as_ref().unwrap(),
                6553.5,
            );
            let m = f.pose.to_c2w(Convention::OpenCv).transpose().to_cols_array();
            traj.push_str(&m.map(|v| v.to_string()).join(" "));
            traj.push('\n');
        }
        std::fs::write(dir.join(TRAJECTORY), traj).unwrap();
        std::fs::write(dir.join(CAM_PARAMS), CAM_JSON).unwrap();
        scene
    }

    #[test]
    fn reads_the_nice_slam_layout() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = sample(tmp.path(), 12);
        assert!(detect(tmp.path()));
        assert_eq!(crate::formats::detect(tmp.path()).unwrap(), Format::Replica);
        let back = read(tmp.path()).expect("read");
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        assert_eq!(back.source_convention, Convention::OpenCv);
        assert_same_cameras(&scene, &back);
        assert_eq!(back.frames[10].name, "frame000010");
        assert_eq!(back.frames[0].image_path, tmp.path().join("results/frame000000.jpg"));
        assert_eq!(back.frames[3].image_path, tmp.path().join("results/frame000003.png"));
        let d = back.frames[3].depth.as_ref().unwrap();
        assert_eq!(d.path, tmp.path().join("results/depth000003.png"));
        assert_eq!(d.encoding, DepthEncoding::Png16 { world_per_unit: 1.0 / 6553.5 });
        let (mut orig, mut rest) = (scene.clone(), back.clone());
        orig.images.remove(0);
        orig.depths.remove(0);
        rest.frames.remove(0);
        assert_same_pixels(&orig, &rest);
        let loaded = load(tmp.path(), &LoadOptions::default()).expect("load");
        assert_eq!(crate::inspect::Inspection::of(&loaded).format, "replica");
    }

    #[test]
    fn without_cam_params_the_nice_slam_camera_is_used_with_a_warning() {
        let tmp = tempfile::tempdir().unwrap();
        let scene_dir = tmp.path().join("room0");
        sample(&scene_dir, 2);
        std::fs::rename(scene_dir.join(CAM_PARAMS), tmp.path().join(CAM_PARAMS)).unwrap();
        let back = read(&scene_dir).expect("cam_params.json of the parent");
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        assert_eq!(back.frames[0].intrinsics, camera());

        std::fs::remove_file(tmp.path().join(CAM_PARAMS)).unwrap();
        let back = read(&scene_dir).expect("defaults");
        let k = back.frames[0].intrinsics;
        assert_eq!((k.width, k.height, k.fx, k.fy, k.cx, k.cy), (1200, 680, 600.0, 600.0, 600.0, 340.0));
        assert_eq!(back.warnings.len(), 1);
        assert!(
            back.warnings[0].contains("NICE-SLAM") && back.warnings[0].contains("cam_params.json"),
            "{:?}",
            back.warnings
        );
        // The 32×24 images do not have the default camera's size: the loader says so.
        let err = load(&scene_dir, &LoadOptions::default()).expect_err("size").to_string();
        assert!(err.contains("frame000000.jpg") && err.contains("1200×680"), "{err}");
    }

    #[test]
    fn bad_files_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        sample(tmp.path(), 3);
        std::fs::remove_file(tmp.path().join("results/frame000002.png")).unwrap();
        let err = load(tmp.path(), &LoadOptions::default()).expect_err("missing image").to_string();
        assert!(err.contains("frame000002.jpg") && err.contains("not found"), "{err}");
        std::fs::remove_file(tmp.path().join("results/depth000001.png")).unwrap();
        let back = read(tmp.path()).expect("read");
        assert!(back.warnings.iter().any(|w| w.contains("1 of 3 frames have no depth") && w.contains("frame000001")));

        let traj = tmp.path().join(TRAJECTORY);
        let text = std::fs::read_to_string(&traj).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines[1].push_str(" 7");
        std::fs::write(&traj, lines.join("\n")).unwrap();
        let err = read(tmp.path()).expect_err("17 numbers").to_string();
        assert!(err.contains("traj.txt") && err.contains("line 2") && err.contains("found 17"), "{err}");

        std::fs::write(
            tmp.path().join(CAM_PARAMS),
            r#"{"camera": {"w": 32, "h": 24.5, "fx": 1, "fy": 1, "cx": 1, "cy": 1}}"#,
        )
        .unwrap();
        let err = read(tmp.path()).expect_err("bad size").to_string();
        assert!(err.contains("cam_params.json") && err.contains("'h' = 24.5"), "{err}");
        std::fs::write(tmp.path().join(CAM_PARAMS), r#"{"camera": {"w": 32, "h": 24, "fy": 1, "cx": 1, "cy": 1}}"#)
            .unwrap();
        let err = read(tmp.path()).expect_err("no fx").to_string();
        assert!(err.contains("cam_params.json") && err.contains("no 'fx'"), "{err}");
    }
}
