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
pub mod polycam;
pub mod record3d;
pub mod replica;
pub mod rgbd_frames;
pub mod scannet;
pub mod transforms_json;
pub(crate) mod writing;

use crate::error::{DataError, Result};
use crate::scene::{Format, Scene};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// Detects the format of a file or folder. Folders are checked in a fixed order
/// (transforms.json, cameras.npz, COLMAP, Neural RGB-D, RGB-D frames, ScanNet, Replica,
/// Record3D, Polycam): a folder that holds more than one layout is read as the first.
pub fn detect(path: &Path) -> Result<Format> {
    if !path.exists() {
        return Err(DataError::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder")));
    }
    let checks: [(Format, fn(&Path) -> bool); 9] = [
        (Format::TransformsJson, transforms_json::detect),
        (Format::IdrNpz, idr_npz::detect),
        (Format::Colmap, colmap::detect),
        (Format::NeuralRgbd, neural_rgbd::detect),
        (Format::RgbdFrames, rgbd_frames::detect),
        (Format::Scannet, scannet::detect),
        (Format::Replica, replica::detect),
        (Format::Record3d, record3d::detect),
        (Format::Polycam, polycam::detect),
    ];
    for (format, check) in checks {
        if check(path) {
            return Ok(format);
        }
    }
    Err(DataError::UnknownFormat {
        path: path.to_path_buf(),
        msg: "expected transforms*.json, cameras.npz, a COLMAP model (cameras/images/points3D .txt or .bin), \
              a Neural RGB-D folder (poses.txt, focal.txt, images/), 7-Scenes frames (frame-N.pose.txt, \
              camera-intrinsics.txt), a ScanNet export (color/, depth/, pose/, intrinsic/), Replica as NICE-SLAM \
              ships it (results/, traj.txt), a Record3D export (metadata, rgbd/) or a Polycam raw export \
              (keyframes/ with images/ and cameras/)"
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
        Format::Scannet => scannet::read(path),
        Format::Replica => replica::read(path),
        Format::Record3d => record3d::read(path),
        Format::Polycam => polycam::read(path),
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

/// The image file `dir/stem.EXT` for the first of [`IMAGE_EXTENSIONS`] that exists, else
/// `dir/stem.expected_ext`, so the loader's error names the file the format calls for.
pub fn find_image(dir: &Path, stem: &str, expected_ext: &str) -> PathBuf {
    let found = resolve_image_path(&dir.join(stem));
    if found.is_file() {
        found
    } else {
        dir.join(format!("{stem}.{expected_ext}"))
    }
}

/// The PNG and JPEG files of a folder (by [`IMAGE_EXTENSIONS`]) with their stems, in natural
/// order, naming the folder when it cannot be read.
pub fn list_images(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut images: Vec<(String, PathBuf)> = list_dir(dir)?
        .into_iter()
        .filter(|p| {
            p.is_file() && p.extension().and_then(|e| e.to_str()).is_some_and(|e| IMAGE_EXTENSIONS.contains(&e))
        })
        .filter_map(|p| Some((p.file_stem()?.to_str()?.to_string(), p)))
        .collect();
    images.sort_by_cached_key(|(stem, _)| natural_key(stem));
    Ok(images)
}

/// Every number of a text file, in order, naming the file and line on failure.
pub fn read_numbers(path: &Path) -> Result<Vec<f64>> {
    let text = crate::error::read_text(path)?;
    let mut v = Vec::new();
    for (i, line) in text.lines().enumerate() {
        v.extend(parse_numbers(line, path, i + 1)?);
    }
    Ok(v)
}

/// Checks a 3×3 camera matrix `[fx s cx; 0 fy cy; 0 0 1]` (row-major) read from `path`.
/// Skew is not modelled: a non-zero one is dropped with a warning.
pub fn check_camera_matrix(k: [[f64; 3]; 3], path: &Path, warnings: &mut Vec<String>) -> Result<[[f64; 3]; 3]> {
    let lower = [k[1][0], k[2][0], k[2][1], k[2][2] - 1.0];
    if lower.iter().any(|x| x.is_nan() || x.abs() > 1e-9) {
        return Err(DataError::invalid(
            path,
            format!("not a camera matrix: expected [fx s cx; 0 fy cy; 0 0 1], found {k:?}"),
        ));
    }
    if k[0][1] != 0.0 {
        warnings.push(format!("{}: skew {} ignored; pixels are taken as rectangular", path.display(), k[0][1]));
    }
    Ok(k)
}

/// Reads a JSON file whose top level is an object, naming the file, and the line and column
/// of a syntax error.
pub fn read_json_object(path: &Path) -> Result<Map<String, Value>> {
    let text = crate::error::read_text(path)?;
    let root = serde_json::from_str(&text).map_err(|e| {
        DataError::invalid(path, format!("invalid JSON (line {}, column {}): {e}", e.line(), e.column()))
    })?;
    match root {
        Value::Object(m) => Ok(m),
        _ => Err(DataError::invalid(path, "the top level must be a JSON object")),
    }
}

/// The number under `key` of a JSON object: `None` when absent or null, an error naming the
/// file, `whose` object it is and the key when it is something else.
pub fn json_number(obj: &Map<String, Value>, key: &str, path: &Path, whose: &str) -> Result<Option<f64>> {
    match obj.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_f64()
            .map(Some)
            .ok_or_else(|| DataError::invalid(path, format!("{whose}: '{key}' must be a number, found {v}"))),
    }
}

/// [`json_number`] for a key that must be there.
pub fn json_required(obj: &Map<String, Value>, key: &str, path: &Path, whose: &str) -> Result<f64> {
    json_number(obj, key, path, whose)?.ok_or_else(|| DataError::invalid(path, format!("{whose}: no '{key}'")))
}

/// An image side given as a JSON number: a whole number of pixels, at least 1.
pub fn json_image_side(obj: &Map<String, Value>, key: &str, path: &Path, whose: &str) -> Result<u32> {
    let v = json_required(obj, key, path, whose)?;
    if !(v >= 1.0 && v <= u32::MAX as f64 && v.fract() == 0.0) {
        return Err(DataError::invalid(path, format!("{whose}: '{key}' = {v} is not a whole number of pixels")));
    }
    Ok(v as u32)
}

/// One warning for the frames skipped because their pose is marked invalid (non-finite
/// numbers, as ScanNet and Neural RGB-D mark frames the tracker lost): the count and the
/// first names.
pub(crate) fn warn_invalid_poses(scene: &mut Scene, source: &Path, skipped: &[String]) {
    if !skipped.is_empty() {
        scene.warnings.push(format!(
            "{}: skipped {} frames whose pose is marked invalid (nan/inf): {}",
            source.display(),
            skipped.len(),
            writing::name_list(skipped)
        ));
    }
}

/// Leaves out the depth of every frame when the first frame's depth map is not at its
/// image's size, with one warning saying so; `why` says why the format's depth has another
/// size. Every cue of a frame must be pixel-aligned with its image (the loader refuses a
/// depth map of another size), and a depth camera's own size and intrinsics cannot be
/// described per frame, so such depth is not used rather than failing the whole scene.
pub(crate) fn drop_unaligned_depth(scene: &mut Scene, why: &str) -> Result<()> {
    let Some((f, src)) = scene.frames.iter().find_map(|f| Some((f, f.depth.as_ref()?))) else { return Ok(()) };
    let (w, h) = crate::image::depth_size(src)?;
    let k = &f.intrinsics;
    if (w, h) == (k.width, k.height) {
        return Ok(());
    }
    scene.warnings.push(format!(
        "{}: the depth maps are {w}×{h} but the images are {}×{} ({why}); the depth is not used, since every \
         cue must be pixel-aligned with its image: to use it, resize the images to the depth maps' size with \
         the depth camera's intrinsics",
        src.path.display(),
        k.width,
        k.height
    ));
    for f in &mut scene.frames {
        f.depth = None;
    }
    Ok(())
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
