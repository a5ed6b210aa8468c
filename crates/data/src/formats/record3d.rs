//! Record3D's export (an unzipped `.r3d`): `metadata` (JSON, written without an extension;
//! `metadata.json` is read too) and `rgbd/N.jpg`, with `rgbd/N.depth` and `rgbd/N.conf`
//! beside them.
//!
//! Conventions, as Record3D writes them and nerfstudio's `record3d_utils.py` reads them:
//! * `w`, `h`: the size of the colour images;
//! * `K`: 9 numbers, the 3×3 camera matrix in column-major order (`fx 0 0 0 fy 0 cx cy 1`),
//!   for `w`×`h`. Its principal point is used (nerfstudio puts it at the image centre
//!   instead, working around an indexing problem of its own);
//! * `poses`: one `[qx, qy, qz, qw, tx, ty, tz]` per frame, a unit quaternion with the
//!   scalar last (as scipy's `Rotation.from_quat` takes it) and a translation: the
//!   camera-to-world pose in ARKit's camera axes (x right, y up, looking along −z: the
//!   OpenGL convention), converted to OpenCV here. The world frame is ARKit's (y up,
//!   against gravity) and is kept;
//! * frame N (from 0) is `poses[N]` with `rgbd/N.jpg`;
//! * `dw`, `dh`: the size of the depth maps; `fps` is not needed.
//!
//! Record3D's depth (`N.depth`, LZFSE-compressed float32 metres at `dw`×`dh`) is not read,
//! with a warning: the project has no LZFSE decoder among its dependencies, and at
//! `dw`×`dh` (256×192 on iPhones, against 720×960 or more for colour) the depth is not
//! pixel-aligned with the images, as every cue must be. The confidence maps (`N.conf`)
//! qualify that depth and are not read either.
//!
//! ```no_run
//! let scene = data::formats::record3d::read(std::path::Path::new("my_capture"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::{
    check_camera_matrix, check_intrinsics, find_image, json_image_side, json_number, list_dir, pose_from_c2w,
    read_json_object,
};
use crate::error::{DataError, Result};
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use glam::{DMat4, DVec3};
use serde_json::Value;
use std::path::{Path, PathBuf};

const FRAMES: &str = "rgbd";
const METADATA: [&str; 2] = ["metadata", "metadata.json"];

/// True for a folder with `rgbd/` and `metadata` (or `metadata.json`).
pub fn detect(path: &Path) -> bool {
    path.is_dir() && path.join(FRAMES).is_dir() && metadata_file(path).is_some()
}

fn metadata_file(path: &Path) -> Option<PathBuf> {
    METADATA.iter().map(|m| path.join(m)).find(|p| p.is_file())
}

/// Reads the described scene: one frame per pose of the metadata.
pub fn read(path: &Path) -> Result<Scene> {
    let Some(meta_path) = metadata_file(path) else {
        return Err(DataError::invalid(
            path.join(METADATA[0]),
            "not found (nor metadata.json); a Record3D export has it",
        ));
    };
    let meta = read_json_object(&meta_path)?;
    let mut scene = Scene::empty(Format::Record3d, path.to_path_buf(), Convention::OpenGl);
    let whose = "the metadata";
    let (w, h) = (json_image_side(&meta, "w", &meta_path, whose)?, json_image_side(&meta, "h", &meta_path, whose)?);
    let k = {
        let v = numbers(meta.get("K"), &meta_path, "'K'")?;
        if v.len() != 9 {
            return Err(DataError::invalid(
                &meta_path,
                format!("'K' must hold the 9 numbers of a 3×3 camera matrix (column-major), found {}", v.len()),
            ));
        }
        // Column-major: element (row r, column c) is K[3c + r].
        let at = |r: usize, c: usize| v[3 * c + r];
        let rows = [[at(0, 0), at(0, 1), at(0, 2)], [at(1, 0), at(1, 1), at(1, 2)], [at(2, 0), at(2, 1), at(2, 2)]];
        let [[fx, _, cx], [_, fy, cy], _] = check_camera_matrix(rows, &meta_path, &mut scene.warnings)?;
        Intrinsics::pinhole(fx, fy, cx, cy, w, h)
    };
    check_intrinsics(&k, &meta_path, "0")?;

    let poses = meta.get("poses").and_then(Value::as_array).ok_or_else(|| {
        DataError::invalid(&meta_path, "no 'poses' array (one [qx, qy, qz, qw, tx, ty, tz] per frame)")
    })?;
    if poses.is_empty() {
        return Err(DataError::invalid(&meta_path, "'poses' is empty: the capture has no frame"));
    }
    let frames_dir = path.join(FRAMES);
    for (i, p) in poses.iter().enumerate() {
        let name = i.to_string();
        let what = format!("'poses'[{i}]");
        let v = numbers(Some(p), &meta_path, &what)?;
        let [qx, qy, qz, qw, tx, ty, tz] = v[..] else {
            return Err(DataError::invalid(
                &meta_path,
                format!("{what} must hold 7 numbers [qx, qy, qz, qw, tx, ty, tz], found {}", v.len()),
            ));
        };
        if !(qx * qx + qy * qy + qz * qz + qw * qw > 1e-12) {
            return Err(DataError::invalid(
                &meta_path,
                format!("{what}: the quaternion ({qx}, {qy}, {qz}, {qw}) is not a rotation"),
            ));
        }
        let mut c2w = DMat4::from_mat3(geom::pose::quat_to_mat(qw, qx, qy, qz));
        c2w.w_axis = DVec3::new(tx, ty, tz).extend(1.0);
        let pose = pose_from_c2w(c2w, Convention::OpenGl, &meta_path, &name)?;
        let image_path = find_image(&frames_dir, &name, "jpg");
        scene.frames.push(Frame::train(name, image_path, k, pose, None));
    }
    let depth_files = list_dir(&frames_dir)?.iter().filter(|p| p.extension().is_some_and(|e| e == "depth")).count();
    if depth_files > 0 {
        let depth_size =
            match (json_number(&meta, "dw", &meta_path, whose)?, json_number(&meta, "dh", &meta_path, whose)?) {
                (Some(dw), Some(dh)) => format!("{dw}×{dh}"),
                _ => "their own size".to_string(),
            };
        scene.warnings.push(format!(
            "{}: the {depth_files} depth files (N.depth, LZFSE-compressed float32 at {depth_size}) are not read: \
             the project has no LZFSE decoder, and depth must be pixel-aligned with the {w}×{h} images; \
             the scene is loaded from its images and poses",
            frames_dir.display()
        ));
    }
    Ok(scene)
}

/// The numbers of a JSON array; `what` names it in errors.
fn numbers(v: Option<&Value>, path: &Path, what: &str) -> Result<Vec<f64>> {
    let bad = || DataError::invalid(path, format!("{what} must be an array of numbers"));
    let a = v.and_then(Value::as_array).ok_or_else(bad)?;
    a.iter().map(|x| x.as_f64().ok_or_else(bad)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::load::load;
    use crate::scene::LoadOptions;
    use glam::DQuat;

    fn camera() -> Intrinsics {
        Intrinsics::pinhole(27.0, 27.5, 15.0, 12.5, W, H)
    }

    /// The metadata Record3D would write for `scene`.
    fn metadata(scene: &Scene) -> serde_json::Value {
        let k = &scene.frames[0].intrinsics;
        let poses: Vec<Vec<f64>> = scene
            .frames
            .iter()
            .map(|f| {
                let m = f.pose.to_c2w(Convention::OpenGl);
                let q = DQuat::from_mat4(&m);
                let t = m.w_axis;
                vec![q.x, q.y, q.z, q.w, t.x, t.y, t.z]
            })
            .collect();
        serde_json::json!({
            "w": k.width, "h": k.height, "dw": 16, "dh": 12, "fps": 60,
            "K": [k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0],
            "poses": poses,
        })
    }

    fn sample(dir: &Path, n: usize) -> Scene {
        let names: Vec<String> = (0..n).map(|i| i.to_string()).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let scene = decoded_scene(Format::Record3d, &names, camera(), false);
        for (i, img) in scene.images.iter().enumerate() {
            write_image(&dir.join(FRAMES).join(format!("{i}.png")), img);
            std::fs::write(dir.join(FRAMES).join(format!("{i}.depth")), b"bvx2 compressed").unwrap();
            std::fs::write(dir.join(FRAMES).join(format!("{i}.conf")), b"bvx2 compressed").unwrap();
        }
        std::fs::write(dir.join("metadata"), metadata(&scene).to_string()).unwrap();
        scene
    }

    #[test]
    fn reads_images_and_poses_and_says_the_depth_is_not_read() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = sample(tmp.path(), 11);
        assert!(detect(tmp.path()));
        assert_eq!(crate::formats::detect(tmp.path()).unwrap(), Format::Record3d);
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.source_convention, Convention::OpenGl);
        assert_same_cameras(&scene, &back);
        assert_same_pixels(&scene, &back);
        assert_eq!(back.frames[10].name, "10");
        assert!(back.frames.iter().all(|f| f.depth.is_none()));
        assert_eq!(back.warnings.len(), 1, "{:?}", back.warnings);
        let w = &back.warnings[0];
        assert!(
            w.contains("11 depth files") && w.contains("LZFSE") && w.contains("16×12") && w.contains("32×24"),
            "{w}"
        );
        let loaded = load(tmp.path(), &LoadOptions::default()).expect("load");
        assert_eq!(crate::inspect::Inspection::of(&loaded).format, "record3d");

        std::fs::rename(tmp.path().join("metadata"), tmp.path().join("metadata.json")).unwrap();
        assert!(detect(tmp.path()));
        assert_same_cameras(&scene, &read(tmp.path()).expect("metadata.json"));
    }

    #[test]
    fn poses_are_arkit_camera_to_world() {
        let tmp = tempfile::tempdir().unwrap();
        sample(tmp.path(), 1);
        // The identity rotation: ARKit's camera looks along world −z with its y up; a quarter
        // turn about world y (qy = qw = √½) turns it to look along world −x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let mut meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(tmp.path().join("metadata")).unwrap()).unwrap();
        meta["poses"] = serde_json::json!([[0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 3.0], [0.0, h, 0.0, h, 0.0, 0.0, 0.0]]);
        std::fs::write(tmp.path().join("metadata"), meta.to_string()).unwrap();
        let back = read(tmp.path()).expect("read");
        let p = &back.frames[0].pose;
        assert!((p.center() - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
        assert!((p.forward() - DVec3::NEG_Z).length() < 1e-12);
        // OpenCV's y axis points down the image: world −y.
        assert!((p.rotation.y_axis - DVec3::NEG_Y).length() < 1e-12);
        assert!((back.frames[1].pose.forward() - DVec3::NEG_X).length() < 1e-12);
        // Frame 1 has no image: the loader names the file the layout calls for.
        let err = load(tmp.path(), &LoadOptions::default()).expect_err("missing image").to_string();
        assert!(err.contains("1.jpg") && err.contains("not found"), "{err}");
    }

    #[test]
    fn bad_metadata_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = sample(tmp.path(), 2);
        let meta_path = tmp.path().join("metadata");
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut m = metadata(&scene);
            f(&mut m);
            std::fs::write(&meta_path, m.to_string()).unwrap();
            read(tmp.path()).expect_err("bad metadata").to_string()
        };
        let err = edit(&|m| m["K"] = serde_json::json!([1, 2, 3]));
        assert!(err.contains("metadata") && err.contains("'K'") && err.contains("found 3"), "{err}");
        // Row-major by mistake: the principal point lands in the bottom row.
        let err = edit(&|m| m["K"] = serde_json::json!([27.0, 0.0, 15.0, 0.0, 27.5, 12.5, 0.0, 0.0, 1.0]));
        assert!(err.contains("not a camera matrix"), "{err}");
        let err = edit(&|m| m["poses"][1] = serde_json::json!([0.0, 0.0, 0.0, 1.0, 1.0]));
        assert!(err.contains("'poses'[1]") && err.contains("7 numbers"), "{err}");
        let err = edit(&|m| m["poses"][0] = serde_json::json!([0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0]));
        assert!(err.contains("'poses'[0]") && err.contains("not a rotation"), "{err}");
        let err = edit(&|m| m["w"] = serde_json::json!("wide"));
        assert!(err.contains("'w' must be a number"), "{err}");
        std::fs::write(&meta_path, "{not json").unwrap();
        let err = read(tmp.path()).expect_err("syntax").to_string();
        assert!(err.contains("metadata") && err.contains("invalid JSON"), "{err}");
    }
}
