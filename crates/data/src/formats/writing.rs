//! Checks and conversions shared by the writers of the RGB-D and COLMAP formats: a scene
//! must be decoded and consistent before anything is written, depths convert to
//! millimetres, matrices print as text.

use crate::error::{DataError, Result};
use crate::image::DepthMap;
use crate::scene::{DepthEncoding, DepthKind, DepthSource, Scene};
use geom::Intrinsics;
use glam::DMat4;
use std::path::{Path, PathBuf};

/// A 16-bit millimetre depth PNG. In 7-Scenes 65535 also marks invalid pixels; the decoder
/// (`image::load_depth`) treats it as invalid, like 0.
pub(crate) fn mm_png_depth(path: PathBuf) -> DepthSource {
    png16_depth(path, 0.001)
}

/// A 16-bit PNG of metric z-depth, `world_per_unit` world units per stored integer.
pub(crate) fn png16_depth(path: PathBuf, world_per_unit: f64) -> DepthSource {
    DepthSource { path, encoding: DepthEncoding::Png16 { world_per_unit }, kind: DepthKind::Metric }
}

/// The warning for frames of a capture that has depth where some frames lack their depth
/// file (`pattern` names the expected file, e.g. `N.png`); none when no frame lacks one.
pub(crate) fn warn_missing_depth(scene: &mut Scene, depth_dir: &Path, pattern: &str, without_depth: &[String]) {
    if without_depth.is_empty() {
        return;
    }
    scene.warnings.push(format!(
        "{}: {} of {} frames have no depth file ({pattern}): {}",
        depth_dir.display(),
        without_depth.len(),
        scene.frames.len(),
        name_list(without_depth)
    ));
}

/// Up to ten names, then a count of the rest.
pub(crate) fn name_list(names: &[String]) -> String {
    let shown: Vec<&str> = names.iter().take(10).map(String::as_str).collect();
    match names.len().saturating_sub(10) {
        0 => shown.join(", "),
        more => format!("{} and {more} more", shown.join(", ")),
    }
}

/// A 4×4 matrix as four lines of four numbers, as Neural RGB-D's `poses.txt` and 7-Scenes's
/// pose files hold them. Shortest round-trip formatting keeps every digit.
pub(crate) fn mat4_text(m: DMat4) -> String {
    (0..4)
        .map(|r| {
            let row = m.row(r);
            format!("{} {} {} {}\n", row.x, row.y, row.z, row.w)
        })
        .collect()
}

/// Checks, before a writer creates anything, that the scene is decoded and its images and
/// depths have their cameras' sizes.
pub(crate) fn check_decoded(scene: &Scene, dir: &Path, format: &str) -> Result<()> {
    if scene.images.len() != scene.frames.len() {
        return Err(DataError::invalid(
            dir,
            format!(
                "cannot write {format}: the scene has {} frames but {} decoded images; load it with decoding on",
                scene.frames.len(),
                scene.images.len()
            ),
        ));
    }
    if !scene.depths.is_empty() && scene.depths.len() != scene.frames.len() {
        return Err(DataError::invalid(
            dir,
            format!(
                "cannot write {format}: the scene has {} frames but {} depth entries",
                scene.frames.len(),
                scene.depths.len()
            ),
        ));
    }
    for (i, (f, img)) in scene.frames.iter().zip(&scene.images).enumerate() {
        let k = &f.intrinsics;
        if (img.width, img.height) != (k.width, k.height) {
            return Err(DataError::invalid(
                dir,
                format!(
                    "frame {}: the image is {}×{} but its camera is {}×{}",
                    f.name, img.width, img.height, k.width, k.height
                ),
            ));
        }
        if let Some(Some(d)) = scene.depths.get(i) {
            if (d.width, d.height) != (k.width, k.height) {
                return Err(DataError::invalid(
                    dir,
                    format!(
                        "frame {}: the depth map is {}×{} but its camera is {}×{}",
                        f.name, d.width, d.height, k.width, k.height
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The one camera all frames share, for formats that store a single camera without
/// distortion.
pub(crate) fn single_camera(scene: &Scene, dir: &Path, format: &str) -> Result<Intrinsics> {
    let Some(first) = scene.frames.first() else {
        return Err(DataError::invalid(dir, format!("cannot write {format}: the scene has no frames")));
    };
    let k = first.intrinsics;
    for f in &scene.frames {
        if f.intrinsics != k {
            return Err(DataError::invalid(
                dir,
                format!(
                    "cannot write {format}: it stores one camera, but frame {} has other intrinsics than frame {}",
                    f.name, first.name
                ),
            ));
        }
    }
    if !k.is_pinhole() {
        let lens = match k.fisheye {
            Some(f) => format!("a fisheye lens {f:?}"),
            None => format!("{:?}", k.distortion),
        };
        return Err(DataError::invalid(
            dir,
            format!("cannot write {format}: it has no lens distortion, but the camera has {lens}"),
        ));
    }
    Ok(k)
}

/// The largest depth written, in millimetres: 65535 marks invalid pixels in 7-Scenes.
const MAX_MM: f64 = 65534.0;

/// Converts a depth map to millimetres for a 16-bit PNG, taking its world units as metres.
/// Valid depths below half a millimetre stay valid (1 mm) rather than becoming holes.
pub(crate) fn depth_to_mm(d: &DepthMap, dir: &Path, frame: &str) -> Result<Vec<u16>> {
    let mm_per_unit = d.world_per_unit * 1000.0;
    d.data
        .iter()
        .map(|&v| {
            if v == 0 {
                return Ok(0);
            }
            let mm = (v as f64 * mm_per_unit).round();
            if mm.is_nan() || mm > MAX_MM {
                return Err(DataError::invalid(
                    dir,
                    format!(
                        "frame {frame}: depth {} m does not fit a 16-bit millimetre PNG (at most {} m)",
                        v as f64 * d.world_per_unit,
                        MAX_MM / 1000.0
                    ),
                ));
            }
            Ok(mm.max(1.0) as u16)
        })
        .collect()
}

/// Every frame's depth in millimetres (`None` where it has none), converted before any file
/// is written so a depth out of range leaves no partial output.
pub(crate) fn depths_in_mm(scene: &Scene, dir: &Path) -> Result<Vec<Option<Vec<u16>>>> {
    scene
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| match scene.depths.get(i) {
            Some(Some(d)) => depth_to_mm(d, dir, &f.name).map(Some),
            _ => Ok(None),
        })
        .collect()
}
