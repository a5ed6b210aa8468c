//! Polycam's raw export: a `keyframes/` folder with `images/N.jpg` and `cameras/N.json`,
//! optionally `depth/N.png` (16-bit millimetres) and `confidence/N.png`, and
//! `corrected_images/` with `corrected_cameras/`, which are read instead when both are there
//! (Polycam's refined poses, as nerfstudio's `polycam_utils` prefers them).
//!
//! The export folder or its `keyframes/` folder may be given. Frames are the camera files,
//! in natural order; each takes the image of its name. A camera file holds `fx fy cx cy`
//! (pixels), `width height` and `t_00 … t_23`, the rows of the 3×4 camera-to-world matrix
//! in ARKit's camera axes (x right, y up, looking along −z: the OpenGL convention),
//! converted to OpenCV here. The world frame is ARKit's (y up, against gravity) and is kept;
//! nerfstudio permutes its axes (rows t_2, t_0, t_1) to make z up, a rotation of the whole
//! scene that changes nothing reconstructed.
//!
//! Polycam's `blur_score` is kept as is: every frame is used, and those below 25 (the
//! cut-off `ns-process-data polycam` applies unless told otherwise) are named in one
//! warning. The LiDAR depth is recorded at a lower resolution than the keyframe images
//! (256×192 against 1024×768); depth of another size than its image is not used, with a
//! warning. The confidence maps qualify that depth and are not read.
//!
//! ```no_run
//! let scene = data::formats::polycam::read(std::path::Path::new("polycam_export"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::{mm_png_depth, name_list, warn_missing_depth};
use super::{
    check_intrinsics, drop_unaligned_depth, find_image, json_image_side, json_number, json_required, list_dir,
    natural_key, pose_from_c2w, read_json_object,
};
use crate::error::{DataError, Result};
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use std::path::{Path, PathBuf};

const KEYFRAMES: &str = "keyframes";

/// The blur score below which `ns-process-data polycam` drops a frame by default.
const NERFSTUDIO_MIN_BLUR_SCORE: f64 = 25.0;

/// True for a Polycam export folder (with `keyframes/`) or its `keyframes/` folder, holding
/// `images/` and `cameras/` (or their `corrected_` versions).
pub fn detect(path: &Path) -> bool {
    keyframes_dir(path).is_some()
}

fn keyframes_dir(path: &Path) -> Option<PathBuf> {
    let has_frames = |d: &Path| {
        [("images", "cameras"), ("corrected_images", "corrected_cameras")]
            .iter()
            .any(|(i, c)| d.join(i).is_dir() && d.join(c).is_dir())
    };
    let named_keyframes = path.file_name().is_some_and(|n| n == KEYFRAMES);
    [path.join(KEYFRAMES)].into_iter().chain(named_keyframes.then(|| path.to_path_buf())).find(|d| has_frames(d))
}

/// Reads the described scene: one frame per camera file, in natural order.
pub fn read(path: &Path) -> Result<Scene> {
    let Some(dir) = keyframes_dir(path) else {
        return Err(DataError::invalid(
            path,
            "no Polycam export here: expected keyframes/ with images/ and cameras/ (or corrected_images/ and \
             corrected_cameras/)",
        ));
    };
    let mut scene = Scene::empty(Format::Polycam, path.to_path_buf(), Convention::OpenGl);
    let corrected = dir.join("corrected_images").is_dir() && dir.join("corrected_cameras").is_dir();
    let (images_dir, cameras_dir) = if corrected {
        (dir.join("corrected_images"), dir.join("corrected_cameras"))
    } else {
        (dir.join("images"), dir.join("cameras"))
    };
    let mut cameras: Vec<(String, PathBuf)> = list_dir(&cameras_dir)?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter_map(|p| Some((p.file_stem()?.to_str()?.to_string(), p)))
        .collect();
    if cameras.is_empty() {
        return Err(DataError::invalid(&cameras_dir, "holds no camera files (N.json)"));
    }
    cameras.sort_by_cached_key(|(stem, _)| natural_key(stem));

    let depth_dir = dir.join("depth");
    let (mut blurred, mut without_depth) = (Vec::new(), Vec::new());
    for (name, camera_file) in &cameras {
        let (intrinsics, pose, blur) = read_camera(camera_file, name)?;
        if blur.is_some_and(|b| b < NERFSTUDIO_MIN_BLUR_SCORE) {
            blurred.push(name.clone());
        }
        let depth_path = depth_dir.join(format!("{name}.png"));
        let depth = if depth_path.is_file() {
            Some(mm_png_depth(depth_path))
        } else {
            if depth_dir.is_dir() {
                without_depth.push(name.clone());
            }
            None
        };
        scene.frames.push(Frame::train(name.clone(), find_image(&images_dir, name, "jpg"), intrinsics, pose, depth));
    }
    if !blurred.is_empty() {
        scene.warnings.push(format!(
            "{}: {} of {} frames have a blur score below {NERFSTUDIO_MIN_BLUR_SCORE} (where ns-process-data polycam \
             drops them); they are used: {}",
            cameras_dir.display(),
            blurred.len(),
            scene.frames.len(),
            name_list(&blurred)
        ));
    }
    warn_missing_depth(&mut scene, &depth_dir, "N.png", &without_depth);
    drop_unaligned_depth(&mut scene, "Polycam records LiDAR depth at a lower resolution than its keyframe images")?;
    Ok(scene)
}

/// The intrinsics, pose and blur score of one camera file.
fn read_camera(path: &Path, name: &str) -> Result<(Intrinsics, geom::Pose, Option<f64>)> {
    let cam = read_json_object(path)?;
    let whose = "the camera";
    let num = |key: &str| json_required(&cam, key, path, whose);
    let k = Intrinsics::pinhole(
        num("fx")?,
        num("fy")?,
        num("cx")?,
        num("cy")?,
        json_image_side(&cam, "width", path, whose)?,
        json_image_side(&cam, "height", path, whose)?,
    );
    check_intrinsics(&k, path, name)?;
    let mut rows = [[0.0, 0.0, 0.0, 1.0]; 4];
    for (r, row) in rows.iter_mut().take(3).enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = num(&format!("t_{r}{c}"))?;
        }
    }
    let c2w = glam::DMat4::from_cols_array_2d(&rows).transpose();
    let pose = pose_from_c2w(c2w, Convention::OpenGl, path, name)?;
    Ok((k, pose, json_number(&cam, "blur_score", path, whose)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::load::load;
    use crate::scene::{DepthEncoding, LoadOptions};

    const NAMES: [&str; 3] = ["2", "10", "11"];

    fn camera() -> Intrinsics {
        Intrinsics::pinhole(26.0, 26.5, 16.25, 11.75, W, H)
    }

    /// The camera file Polycam would write for frame `i` of `scene`.
    fn camera_json(scene: &Scene, i: usize, blur: f64) -> serde_json::Value {
        let f = &scene.frames[i];
        let k = &f.intrinsics;
        let m = f.pose.to_c2w(Convention::OpenGl);
        let mut o = serde_json::json!({
            "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height,
            "blur_score": blur, "timestamp": 1234,
        });
        for r in 0..3 {
            for c in 0..4 {
                o[format!("t_{r}{c}")] = m.row(r)[c].into();
            }
        }
        o
    }

    /// A raw export under `dir` with `images/`, `cameras/` and `depth/` (`prefix` "corrected_"
    /// writes the corrected folders instead of the plain ones).
    fn write_export(dir: &Path, scene: &Scene, prefix: &str) {
        let kf = dir.join(KEYFRAMES);
        std::fs::create_dir_all(kf.join(format!("{prefix}cameras"))).unwrap();
        for (i, f) in scene.frames.iter().enumerate() {
            write_image(&kf.join(format!("{prefix}images")).join(format!("{}.png", f.name)), &scene.images[i]);
            let blur = if i == 1 { 12.0 } else { 80.0 };
            let cam = camera_json(scene, i, blur).to_string();
            std::fs::write(kf.join(format!("{prefix}cameras")).join(format!("{}.json", f.name)), cam).unwrap();
            if let Some(d) = &scene.depths[i] {
                write_mm_depth(&kf.join("depth").join(format!("{}.png", f.name)), d);
            }
        }
    }

    #[test]
    fn reads_the_raw_export() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = decoded_scene(Format::Polycam, &NAMES, camera(), true);
        write_export(tmp.path(), &scene, "");
        assert!(detect(tmp.path()) && detect(&tmp.path().join(KEYFRAMES)));
        assert_eq!(crate::formats::detect(tmp.path()).unwrap(), Format::Polycam);
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.source_convention, Convention::OpenGl);
        assert_same_cameras(&scene, &back);
        assert_same_pixels(&scene, &back);
        let d = back.frames[0].depth.as_ref().expect("depth");
        assert_eq!(d.path, tmp.path().join("keyframes/depth/2.png"));
        assert_eq!(d.encoding, DepthEncoding::Png16 { world_per_unit: 0.001 });
        assert_eq!(back.warnings.len(), 1, "{:?}", back.warnings);
        let w = &back.warnings[0];
        assert!(w.contains("1 of 3 frames have a blur score below 25") && w.contains(": 10"), "{w}");
        let loaded = load(&tmp.path().join(KEYFRAMES), &LoadOptions::default()).expect("load");
        assert_eq!(loaded.frames.len(), 3);
        assert_eq!(crate::inspect::Inspection::of(&loaded).format, "polycam");
    }

    #[test]
    fn corrected_cameras_are_preferred() {
        let tmp = tempfile::tempdir().unwrap();
        let plain = decoded_scene(Format::Polycam, &NAMES, camera(), false);
        write_export(tmp.path(), &plain, "");
        // The corrected poses are those of other frames: the reader must take them.
        let mut corrected = decoded_scene(Format::Polycam, &["a", "b", "c", "d"], camera(), false);
        corrected.frames.drain(..1);
        corrected.images.drain(..1);
        corrected.depths.drain(..1);
        for (f, name) in corrected.frames.iter_mut().zip(NAMES) {
            f.name = name.to_string();
        }
        write_export(tmp.path(), &corrected, "corrected_");
        let back = read(tmp.path()).expect("read");
        assert_same_cameras(&corrected, &back);
        assert_eq!(back.frames[0].image_path, tmp.path().join("keyframes/corrected_images/2.png"));
    }

    #[test]
    fn low_resolution_depth_is_left_out_and_bad_cameras_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = decoded_scene(Format::Polycam, &NAMES, camera(), true);
        write_export(tmp.path(), &scene, "");
        let small = crate::image::DepthMap::from_f32(8, 6, &[1.0; 48], crate::scene::DepthKind::Metric);
        for name in NAMES {
            write_mm_depth(&tmp.path().join("keyframes/depth").join(format!("{name}.png")), &small);
        }
        let back = read(tmp.path()).expect("read");
        assert!(back.frames.iter().all(|f| f.depth.is_none()));
        assert!(back.warnings.iter().any(|w| w.contains("8×6") && w.contains("LiDAR")), "{:?}", back.warnings);

        let cam = tmp.path().join("keyframes/cameras/10.json");
        let mut o = camera_json(&scene, 1, 80.0);
        o.as_object_mut().unwrap().remove("t_12");
        std::fs::write(&cam, o.to_string()).unwrap();
        let err = read(tmp.path()).expect_err("no t_12").to_string();
        assert!(err.contains("10.json") && err.contains("no 't_12'"), "{err}");
        o["t_12"] = 0.5.into();
        o["cx"] = 400.0.into();
        std::fs::write(&cam, o.to_string()).unwrap();
        let err = read(tmp.path()).expect_err("principal point").to_string();
        assert!(err.contains("10.json") && err.contains("outside the 32×24 image"), "{err}");

        std::fs::write(&cam, camera_json(&scene, 1, 80.0).to_string()).unwrap();
        std::fs::remove_file(tmp.path().join("keyframes/images/11.png")).unwrap();
        let err = load(tmp.path(), &LoadOptions::default()).expect_err("missing image").to_string();
        assert!(err.contains("images/11.jpg") && err.contains("not found"), "{err}");
    }
}
