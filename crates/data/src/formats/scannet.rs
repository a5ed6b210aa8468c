//! ScanNet's exported layout, as its SensReader writes it and NICE-SLAM and MonoSDF read it:
//! `color/N.jpg`, `depth/N.png` (16-bit millimetres, 0 = invalid), `pose/N.txt` (4×4
//! camera-to-world, OpenCV axes) and `intrinsic/intrinsic_color.txt` (4×4, the camera matrix
//! K in its top-left 3×3, row-major), with `intrinsic_depth.txt` beside it for the depth
//! camera.
//!
//! The given folder is read, else its `frames/` subfolder (NICE-SLAM's
//! `scans/sceneXXXX_XX/frames`). Frames are the pose files, in natural order; each takes
//! the colour image of its number. ScanNet marks the frames its tracker lost by writing
//! `-inf` into their pose: they are skipped with one warning.
//!
//! Raw ScanNet records colour at 1296×968 and depth at 640×480 with the depth camera's own
//! intrinsics (`intrinsic_depth.txt`). Every cue of a frame must be pixel-aligned with its
//! image, so depth of another size than the colour images is not used, with a warning. A
//! layout whose colour images were resized to the depth size (as NICE-SLAM does when it
//! loads them), with an `intrinsic_color.txt` for that size, loads with its depth.
//!
//! ```no_run
//! let scene = data::formats::scannet::read(std::path::Path::new("scans/scene0000_00"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::{mm_png_depth, warn_missing_depth};
use super::{
    check_camera_matrix, check_intrinsics, drop_unaligned_depth, find_image, list_dir, natural_key, parse_mat4_rows,
    pose_from_c2w, read_numbers, warn_invalid_poses,
};
use crate::error::{DataError, Result};
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use std::path::{Path, PathBuf};

/// The colour camera's matrix, relative to the layout's folder.
const INTRINSIC_COLOR: [&str; 2] = ["intrinsic", "intrinsic_color.txt"];

/// True for a folder with `color/` and `pose/` folders, here or in `frames/`. The intrinsics
/// are not required here, so that a missing file is reported by [`read`] rather than as an
/// unknown format.
pub fn detect(path: &Path) -> bool {
    layout_dir(path).is_some()
}

/// The folder holding `color/` and `pose/`: the given one, else its `frames/` subfolder.
fn layout_dir(path: &Path) -> Option<PathBuf> {
    [path.to_path_buf(), path.join("frames")].into_iter().find(|d| d.join("color").is_dir() && d.join("pose").is_dir())
}

/// Reads the described scene: one frame per pose file with a valid pose, in natural order.
pub fn read(path: &Path) -> Result<Scene> {
    let Some(dir) = layout_dir(path) else {
        return Err(DataError::invalid(
            path,
            "no ScanNet export here: expected color/ and pose/ folders, here or in frames/",
        ));
    };
    let mut scene = Scene::empty(Format::Scannet, path.to_path_buf(), Convention::OpenCv);
    let k_file = INTRINSIC_COLOR.iter().fold(dir.clone(), |p, part| p.join(part));
    if !k_file.is_file() {
        return Err(DataError::invalid(
            &k_file,
            "not found; a ScanNet export needs the colour camera's matrix (4×4, K in its top-left 3×3) there",
        ));
    }
    let [[fx, _, cx], [_, fy, cy], _] = read_k4(&k_file, &mut scene.warnings)?;

    let pose_dir = dir.join("pose");
    let mut stems: Vec<String> = list_dir(&pose_dir)?
        .iter()
        .filter_map(|p| p.file_name()?.to_str()?.strip_suffix(".txt").map(str::to_string))
        .collect();
    if stems.is_empty() {
        return Err(DataError::invalid(&pose_dir, "holds no pose files (N.txt, a 4×4 camera-to-world matrix each)"));
    }
    stems.sort_by_cached_key(|s| natural_key(s));

    let color_dir = dir.join("color");
    let depth_dir = dir.join("depth");
    let has_depth = depth_dir.is_dir();
    let mut intrinsics: Option<Intrinsics> = None;
    let (mut skipped, mut without_depth) = (Vec::new(), Vec::new());
    for stem in &stems {
        let pose_file = pose_dir.join(format!("{stem}.txt"));
        let values = read_numbers(&pose_file)?;
        if values.iter().any(|v| !v.is_finite()) {
            skipped.push(stem.clone());
            continue;
        }
        let m = parse_mat4_rows(&values, &pose_file, "camera-to-world pose")?;
        let pose = pose_from_c2w(m, Convention::OpenCv, &pose_file, stem)?;
        let image_path = find_image(&color_dir, stem, "jpg");
        let k = match intrinsics {
            Some(k) => k,
            None => {
                let (width, height) = crate::image::image_size(&image_path)?;
                let k = Intrinsics::pinhole(fx, fy, cx, cy, width, height);
                check_intrinsics(&k, &k_file, stem)?;
                *intrinsics.insert(k)
            }
        };
        let depth_path = depth_dir.join(format!("{stem}.png"));
        let depth = if depth_path.is_file() {
            Some(mm_png_depth(depth_path))
        } else {
            if has_depth {
                without_depth.push(stem.clone());
            }
            None
        };
        scene.frames.push(Frame::train(stem.clone(), image_path, k, pose, depth));
    }
    if scene.frames.is_empty() {
        return Err(DataError::invalid(
            &pose_dir,
            format!("every pose is invalid (contains nan or inf), so no frame can be used; {} pose files", stems.len()),
        ));
    }
    warn_invalid_poses(&mut scene, &pose_dir, &skipped);
    warn_missing_depth(&mut scene, &depth_dir, "N.png", &without_depth);
    drop_unaligned_depth(
        &mut scene,
        "ScanNet's depth camera records at its own size, with the intrinsics of intrinsic/intrinsic_depth.txt",
    )?;
    Ok(scene)
}

/// Reads a 4×4 intrinsics file and returns the camera matrix in its top-left 3×3.
fn read_k4(path: &Path, warnings: &mut Vec<String>) -> Result<[[f64; 3]; 3]> {
    let m = parse_mat4_rows(&read_numbers(path)?, path, "intrinsics")?.transpose().to_cols_array_2d();
    check_camera_matrix(
        [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]],
        path,
        warnings,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::image::DepthMap;
    use crate::load::load;
    use crate::scene::LoadOptions;
    use crate::scene::{DepthEncoding, DepthKind};

    /// ScanNet's own numbering: 0, 1, 2, …, 10 (natural order differs from text order).
    const NAMES: [&str; 4] = ["0", "1", "2", "10"];

    fn camera() -> Intrinsics {
        Intrinsics::pinhole(28.0, 29.5, 15.5, 12.25, W, H)
    }

    fn k4_text(k: &Intrinsics) -> String {
        format!("{} 0 {} 0\n0 {} {} 0\n0 0 1 0\n0 0 0 1\n", k.fx, k.cx, k.fy, k.cy)
    }

    /// Writes `scene` in the exported layout under `dir`, colour as JPEG for the first frame
    /// (what ScanNet writes) and PNG for the others (exact pixels to compare).
    fn write_layout(scene: &Scene, dir: &Path) {
        for sub in ["color", "depth", "pose", "intrinsic"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        for (i, f) in scene.frames.iter().enumerate() {
            let ext = if i == 0 { "jpg" } else { "png" };
            write_image(&dir.join("color").join(format!("{}.{ext}", f.name)), &scene.images[i]);
            if let Some(d) = &scene.depths[i] {
                write_mm_depth(&dir.join("depth").join(format!("{}.png", f.name)), d);
            }
            let text = crate::formats::writing::mat4_text(f.pose.to_c2w(Convention::OpenCv));
            std::fs::write(dir.join("pose").join(format!("{}.txt", f.name)), text).unwrap();
        }
        let k = scene.frames[0].intrinsics;
        std::fs::write(dir.join("intrinsic").join("intrinsic_color.txt"), k4_text(&k)).unwrap();
        std::fs::write(dir.join("intrinsic").join("intrinsic_depth.txt"), k4_text(&k)).unwrap();
    }

    fn sample(dir: &Path) -> Scene {
        let scene = decoded_scene(Format::Scannet, &NAMES, camera(), true);
        write_layout(&scene, dir);
        scene
    }

    #[test]
    fn reads_the_exported_layout() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = sample(tmp.path());
        assert!(detect(tmp.path()));
        assert_eq!(crate::formats::detect(tmp.path()).unwrap(), Format::Scannet);
        for other in
            [super::super::rgbd_frames::detect, super::super::neural_rgbd::detect, super::super::colmap::detect]
        {
            assert!(!other(tmp.path()));
        }
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.format, Format::Scannet);
        assert_eq!(back.source_convention, Convention::OpenCv);
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        assert_same_cameras(&scene, &back);
        assert_eq!(back.frames[0].image_path, tmp.path().join("color").join("0.jpg"));
        for f in &back.frames[1..] {
            assert_eq!(f.image_path, tmp.path().join("color").join(format!("{}.png", f.name)));
        }
        for f in &back.frames {
            let depth = f.depth.as_ref().expect("depth");
            assert_eq!(depth.path, tmp.path().join("depth").join(format!("{}.png", f.name)));
            assert_eq!(depth.encoding, DepthEncoding::Png16 { world_per_unit: 0.001 });
            assert_eq!(depth.kind, DepthKind::Metric);
        }
        // The PNG frames decode to the written pixels; the whole scene loads and inspects.
        let mut rest = back.clone();
        rest.frames.remove(0);
        let mut orig = scene.clone();
        orig.images.remove(0);
        orig.depths.remove(0);
        assert_same_pixels(&orig, &rest);
        let loaded = load(tmp.path(), &LoadOptions::default()).expect("load");
        assert_eq!(loaded.depths.iter().filter(|d| d.is_some()).count(), 4);
        assert_eq!(crate::inspect::Inspection::of(&loaded).format, "scannet");
        // The formats detected before keep their precedence over the new layouts.
        std::fs::write(tmp.path().join("transforms.json"), "{}").unwrap();
        assert_eq!(crate::formats::detect(tmp.path()).unwrap(), Format::TransformsJson);
    }

    #[test]
    fn the_frames_folder_of_nice_slam_is_found() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = decoded_scene(Format::Scannet, &NAMES[..2], camera(), false);
        write_layout(&scene, &tmp.path().join("frames"));
        assert!(detect(tmp.path()));
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.source, tmp.path());
        assert_same_cameras(&scene, &back);
    }

    #[test]
    fn invalid_poses_are_skipped_with_one_warning() {
        let tmp = tempfile::tempdir().unwrap();
        sample(tmp.path());
        for name in ["1", "10"] {
            std::fs::write(
                tmp.path().join("pose").join(format!("{name}.txt")),
                "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n",
            )
            .unwrap();
        }
        let back = read(tmp.path()).expect("read");
        let got: Vec<&str> = back.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(got, ["0", "2"]);
        assert_eq!(back.warnings.len(), 1, "{:?}", back.warnings);
        let w = &back.warnings[0];
        assert!(w.contains("skipped 2 frames") && w.contains("1, 10") && w.contains("pose"), "{w}");

        for name in ["0", "2"] {
            std::fs::write(
                tmp.path().join("pose").join(format!("{name}.txt")),
                "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
            )
            .unwrap();
        }
        let err = read(tmp.path()).expect_err("no valid pose").to_string();
        assert!(err.contains("pose") && err.contains("every pose is invalid"), "{err}");
    }

    #[test]
    fn depth_of_another_size_is_left_out_with_a_warning() {
        let tmp = tempfile::tempdir().unwrap();
        sample(tmp.path());
        for name in NAMES {
            let half = DepthMap::from_f32(W / 2, H / 2, &vec![1.5; (W * H / 4) as usize], DepthKind::Metric);
            write_mm_depth(&tmp.path().join("depth").join(format!("{name}.png")), &half);
        }
        let back = read(tmp.path()).expect("read");
        assert!(back.frames.iter().all(|f| f.depth.is_none()));
        let w = back.warnings.join("\n");
        assert!(w.contains("16×12") && w.contains("32×24") && w.contains("intrinsic_depth.txt"), "{w}");
        assert!(load(tmp.path(), &LoadOptions::default()).is_ok(), "the scene loads without the depth");
    }

    #[test]
    fn missing_and_bad_files_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        sample(tmp.path());
        std::fs::remove_file(tmp.path().join("depth").join("2.png")).unwrap();
        let back = read(tmp.path()).expect("read");
        assert!(back.warnings.iter().any(|w| w.contains("1 of 4 frames have no depth") && w.contains('2')));

        std::fs::remove_file(tmp.path().join("color").join("10.png")).unwrap();
        let err = load(tmp.path(), &LoadOptions::default()).expect_err("missing image").to_string();
        assert!(err.contains("10.jpg") && err.contains("not found"), "{err}");

        std::fs::write(tmp.path().join("pose").join("2.txt"), "1 0 0\n").unwrap();
        let err = read(tmp.path()).expect_err("short pose").to_string();
        assert!(err.contains("2.txt") && err.contains("16 numbers"), "{err}");

        std::fs::write(
            tmp.path().join("intrinsic").join("intrinsic_color.txt"),
            "585 0 320 0\n0 585 240 0\n0 0 1 0\n0 0 0 1\n",
        )
        .unwrap();
        let err = read(tmp.path()).expect_err("camera of another image").to_string();
        assert!(err.contains("intrinsic_color.txt") && err.contains("outside the 32×24 image"), "{err}");

        std::fs::remove_file(tmp.path().join("intrinsic").join("intrinsic_color.txt")).unwrap();
        assert!(detect(tmp.path()), "still recognised");
        let err = read(tmp.path()).expect_err("no intrinsics").to_string();
        assert!(err.contains("intrinsic_color.txt") && err.contains("not found"), "{err}");
    }
}
