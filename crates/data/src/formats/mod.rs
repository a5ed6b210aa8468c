//! One module per input format. Each provides
//! * `detect(path) -> bool`: whether a file or folder is in this format;
//! * `read(path) -> Result<Scene>`: the *described* scene (frames with full-resolution
//!   intrinsics and OpenCV camera-to-world poses in the dataset's world frame, paths of the
//!   images and cues; no pixels). A format that carries its own normalisation (IDR's
//!   `scale_mat`) sets it; otherwise [`crate::load`] derives one;
//! * `write(scene, dir)`, where the project can write the format: writes a decoded scene.
//!
//! Shared conversions (poses, intrinsics, file lookup) live here so the loaders do not
//! repeat them.

pub mod colmap;
#[cfg(test)]
pub(crate) mod fixtures;
pub mod idr_npz;
pub mod neural_rgbd;
pub mod rgbd_frames;
pub mod transforms_json;
pub(crate) mod writing;

use crate::error::{DataError, Result};
use crate::scene::{Format, Scene};
use std::path::{Path, PathBuf};

/// Detects the format of a file or folder. Folders are checked in a fixed order
/// (transforms.json, cameras.npz, COLMAP, Neural RGB-D, RGB-D frames).
pub fn detect(path: &Path) -> Result<Format> {
    if !path.exists() {
        return Err(DataError::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder")));
    }
    let checks: [(Format, fn(&Path) -> bool); 5] = [
        (Format::TransformsJson, transforms_json::detect),
        (Format::IdrNpz, idr_npz::detect),
        (Format::Colmap, colmap::detect),
        (Format::NeuralRgbd, neural_rgbd::detect),
        (Format::RgbdFrames, rgbd_frames::detect),
    ];
    for (format, check) in checks {
        if check(path) {
            return Ok(format);
        }
    }
    Err(DataError::UnknownFormat {
        path: path.to_path_buf(),
        msg: "expected transforms*.json, cameras.npz, a COLMAP model (cameras/images/points3D .txt or .bin), \
              a Neural RGB-D folder (poses.txt, focal.txt, images/) or 7-Scenes frames (frame-N.pose.txt, camera-intrinsics.txt)"
            .to_string(),
    })
}

/// Reads the described scene with the loader of `format`.
pub fn read(format: Format, path: &Path) -> Result<Scene> {
    match format {
        Format::TransformsJson => transforms_json::read(path),
        Format::IdrNpz => idr_npz::read(path),
        Format::Colmap => colmap::read(path),
        Format::NeuralRgbd => neural_rgbd::read(path),
        Format::RgbdFrames => rgbd_frames::read(path),
    }
}

/// Image file extensions tried, in order, when a path is given without one.
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"];

/// Resolves an image path that may lack its extension (NeRF-synthetic writes
/// `./train/r_0`): the path itself if it exists, else the first existing `path.EXT`.
/// Returns the path as given when nothing exists, so the decoder's error names it.
pub fn resolve_image_path(path: &Path) -> PathBuf {
    if path.is_file() {
        return path.to_path_buf();
    }
    for ext in IMAGE_EXTENSIONS {
        let mut s = path.as_os_str().to_owned();
        s.push(".");
        s.push(ext);
        let p = PathBuf::from(s);
        if p.is_file() {
            return p;
        }
    }
    path.to_path_buf()
}

/// Parses whitespace-separated numbers, naming the file and line on failure.
pub fn parse_numbers(text: &str, path: &Path, line_no: usize) -> Result<Vec<f64>> {
    text.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>().map_err(|_| DataError::invalid(path, format!("line {line_no}: '{s}' is not a number")))
        })
        .collect()
}

/// Reads a 4×4 matrix written as 4 lines of 4 numbers (or 16 numbers in any layout),
/// row-major, as 7-Scenes and Neural RGB-D store poses.
pub fn parse_mat4_rows(values: &[f64], path: &Path, what: &str) -> Result<glam::DMat4> {
    if values.len() != 16 {
        return Err(DataError::invalid(
            path,
            format!("{what}: expected 16 numbers (a 4×4 matrix), found {}", values.len()),
        ));
    }
    let mut rows = [[0.0; 4]; 4];
    for r in 0..4 {
        rows[r].copy_from_slice(&values[r * 4..r * 4 + 4]);
    }
    Ok(glam::DMat4::from_cols_array_2d(&rows).transpose())
}

/// Converts a stored camera-to-world matrix into a pose, naming the file and frame.
pub fn pose_from_c2w(m: glam::DMat4, convention: geom::Convention, path: &Path, frame: &str) -> Result<geom::Pose> {
    geom::Pose::from_c2w(m, convention).map_err(|e| DataError::invalid(path, format!("frame {frame}: {e}")))
}

/// Checks intrinsics, naming the file and frame: numbers that are valid at all
/// ([`geom::Intrinsics::validate`]) and that a real camera can have
/// ([`geom::Intrinsics::check_plausible`]: the principal point inside the image, a
/// distortion a lens can have).
pub fn check_intrinsics(k: &geom::Intrinsics, path: &Path, frame: &str) -> Result<()> {
    k.validate().map_err(|e| DataError::invalid(path, format!("frame {frame}: bad intrinsics: {e}")))?;
    k.check_plausible().map_err(|e| DataError::invalid(path, format!("frame {frame}: {e}")))
}

/// Sorted list of the entries of a folder, naming it on failure.
pub fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut v: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    v.sort();
    Ok(v)
}

/// Sorts file names naturally (`frame-2` before `frame-10`).
pub fn natural_key(s: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    let mut text = String::new();
    let mut num: Option<u64> = None;
    for c in s.chars() {
        if let Some(d) = c.to_digit(10) {
            num = Some(num.unwrap_or(0).saturating_mul(10).saturating_add(d as u64));
        } else {
            if let Some(n) = num.take() {
                out.push((std::mem::take(&mut text), n));
            }
            text.push(c);
        }
    }
    out.push((text, num.unwrap_or(0)));
    out
}
