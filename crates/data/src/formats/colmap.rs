//! COLMAP sparse models: `cameras`, `images` and `points3D`, text or binary.
//!
//! The model is looked for in the given folder, then in `sparse/0`, `sparse` and
//! `colmap/sparse/0` below it (a model file may be given too); the images in the nearest
//! `images/` folder at or above the model. COLMAP stores world-to-camera poses (a Hamilton
//! quaternion and a translation) in OpenCV camera axes and puts pixel centres at
//! half-integers, as this project does, so poses and intrinsics need no change of
//! convention. The binary layouts are those of COLMAP's `read_write_model`.
//!
//! ```no_run
//! let scene = data::formats::colmap::read(std::path::Path::new("garden"))?;
//! println!("{} images, {} sparse points", scene.frames.len(), scene.points.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::check_decoded;
use super::{natural_key, parse_numbers};
use crate::error::{self, DataError, Result};
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Distortion, Fisheye, Intrinsics, Pose};
use glam::{DQuat, DVec3};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// Where a model is looked for, relative to the dataset folder, in order.
const MODEL_DIRS: [&str; 4] = ["", "sparse/0", "sparse", "colmap/sparse/0"];

/// COLMAP's camera models in id order (the id is the index, as `cameras.bin` stores it)
/// with their parameter counts. The unsupported ones are listed so errors can name them.
const CAMERA_MODELS: [(&str, usize); 12] = [
    ("SIMPLE_PINHOLE", 3),
    ("PINHOLE", 4),
    ("SIMPLE_RADIAL", 4),
    ("RADIAL", 5),
    ("OPENCV", 8),
    ("OPENCV_FISHEYE", 8),
    ("FULL_OPENCV", 12),
    ("FOV", 5),
    ("SIMPLE_RADIAL_FISHEYE", 4),
    ("RADIAL_FISHEYE", 5),
    ("THIN_PRISM_FISHEYE", 12),
    ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
];

const SUPPORTED: &str = "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, OPENCV_FISHEYE";

/// Advice appended to errors about damaged binary files.
const REEXPORT_HINT: &str = "; re-export the model (e.g. `colmap model_converter --output_type TXT`)";

/// True for a folder holding a COLMAP model (directly or in one of the usual subfolders),
/// or for one of a model's files.
pub fn detect(path: &Path) -> bool {
    find_model_dir(path).is_some()
}

/// Reads the described scene of a COLMAP model: one frame per registered image, sorted by
/// image name, and the sparse points.
pub fn read(path: &Path) -> Result<Scene> {
    let model = find_model_dir(path).ok_or_else(|| {
        DataError::invalid(
            path,
            "no COLMAP model found: expected cameras.{txt,bin} and images.{txt,bin} here \
             or in sparse/0, sparse or colmap/sparse/0",
        )
    })?;
    let mut scene = Scene::empty(Format::Colmap, path.to_path_buf(), Convention::OpenCv);

    let parts = ["cameras", "images", "points3D"].map(|stem| part_file(&model, stem));
    let doubled: Vec<&str> = parts
        .iter()
        .filter(|p| p.as_ref().is_some_and(|p| p.both))
        .map(|p| p.as_ref().map_or("", |p| p.stem))
        .collect();
    if !doubled.is_empty() {
        scene.warnings.push(format!(
            "{}: the model has both .bin and .txt files for {}; reading the binary ones, as COLMAP does",
            model.display(),
            doubled.join(", ")
        ));
    }
    let [Some(cameras_part), Some(images_part), points_part] = parts else {
        // find_model_dir only returns folders holding both parts.
        return Err(DataError::invalid(&model, "the model lacks cameras or images"));
    };

    let cameras_file = &cameras_part.path;
    let cameras = if cameras_part.binary { read_cameras_bin(cameras_file)? } else { read_cameras_text(cameras_file)? };
    let images_file = &images_part.path;
    let mut images = if images_part.binary {
        read_images_bin(images_file, &mut scene.warnings)?
    } else {
        read_images_text(images_file)?
    };
    if images.is_empty() {
        return Err(DataError::invalid(images_file, "the model has no registered images"));
    }
    match points_part {
        Some(p) if p.binary => scene.points = read_points_bin(&p.path, &mut scene.warnings)?,
        Some(p) => scene.points = read_points_text(&p.path, &mut scene.warnings)?,
        None => scene.warnings.push(format!(
            "{}: no points3D.txt or points3D.bin; the scene bounds come from the cameras alone",
            model.display()
        )),
    }

    let images_dir = find_images_dir(path, &model);
    if !images_dir.is_dir() {
        scene.warnings.push(format!(
            "no images/ folder found beside or above the model {}; looking for the images in {}",
            model.display(),
            images_dir.display()
        ));
    }

    images.sort_by_cached_key(|img| (natural_key(&img.name), img.name.clone()));
    let mut ids = HashSet::new();
    let mut names = HashSet::new();
    for img in &images {
        if !ids.insert(img.id) {
            return Err(DataError::invalid(images_file, format!("{}: image id {} appears twice", img.at, img.id)));
        }
        if !names.insert(img.name.as_str()) {
            scene.warnings.push(format!(
                "{}: image '{}' is registered more than once",
                images_file.display(),
                img.name
            ));
        }
        let intrinsics = *cameras.get(&img.camera_id).ok_or_else(|| {
            DataError::invalid(
                images_file,
                format!(
                    "{}: image '{}' uses camera {}, which {} does not define",
                    img.at,
                    img.name,
                    img.camera_id,
                    cameras_file.display()
                ),
            )
        })?;
        let pose = image_pose(img)
            .map_err(|msg| DataError::invalid(images_file, format!("{}: image '{}': {msg}", img.at, img.name)))?;
        scene.frames.push(Frame::train(frame_name(&img.name), images_dir.join(&img.name), intrinsics, pose, None));
    }
    Ok(scene)
}

/// Writes a decoded scene as a text COLMAP model in `dir/sparse/0` with its images as PNGs
/// in `dir/images`. Frames with identical intrinsics share a camera; undistorted cameras are
/// written as PINHOLE, distorted ones as OPENCV, fisheyes as OPENCV_FISHEYE.
pub fn write(scene: &Scene, dir: &Path) -> Result<()> {
    check_decoded(scene, dir, "COLMAP")?;
    let model = dir.join("sparse").join("0");
    let images_dir = dir.join("images");

    // Cameras first: a distortion COLMAP's OPENCV model cannot hold fails before any file is written.
    let mut cameras: Vec<Intrinsics> = Vec::new();
    let mut camera_of = Vec::with_capacity(scene.frames.len());
    for f in &scene.frames {
        let idx = match cameras.iter().position(|c| *c == f.intrinsics) {
            Some(i) => i,
            None => {
                if f.intrinsics.distortion.k3 != 0.0 {
                    return Err(DataError::invalid(
                        dir,
                        format!(
                            "frame {}: k3 = {} cannot be stored in COLMAP's OPENCV model (k1 k2 p1 p2)",
                            f.name, f.intrinsics.distortion.k3
                        ),
                    ));
                }
                cameras.push(f.intrinsics);
                cameras.len() - 1
            }
        };
        camera_of.push(idx + 1);
    }
    let mut cameras_txt = format!(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\
         # Number of cameras: {}\n",
        cameras.len()
    );
    for (i, k) in cameras.iter().enumerate() {
        let d = k.distortion;
        let (model, extra) = match k.fisheye {
            Some(f) => ("OPENCV_FISHEYE", format!(" {} {} {} {}", f.k1, f.k2, f.k3, f.k4)),
            None if d.is_none() => ("PINHOLE", String::new()),
            None => ("OPENCV", format!(" {} {} {} {}", d.k1, d.k2, d.p1, d.p2)),
        };
        let line = format!("{} {model} {} {} {} {} {} {}{extra}\n", i + 1, k.width, k.height, k.fx, k.fy, k.cx, k.cy);
        cameras_txt.push_str(&line);
    }

    let file_names = image_file_names(scene);
    let mut images_txt = format!(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n\
         # Number of images: {}\n",
        scene.frames.len()
    );
    for (i, f) in scene.frames.iter().enumerate() {
        let (r, t) = f.pose.to_w2c();
        let mut q = DQuat::from_mat3(&r).normalize();
        // q and −q are the same rotation; COLMAP writes the one with qw ≥ 0.
        if q.w < 0.0 {
            q = -q;
        }
        images_txt.push_str(&format!(
            "{} {} {} {} {} {} {} {} {} {}\n\n",
            i + 1,
            q.w,
            q.x,
            q.y,
            q.z,
            t.x,
            t.y,
            t.z,
            camera_of[i],
            file_names[i]
        ));
    }

    let mut points_txt = format!(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n\
         # Number of points: {}\n",
        scene.points.len()
    );
    // The scene keeps no colours, reprojection errors or tracks: grey, 0 and an empty track.
    for (i, p) in scene.points.iter().enumerate() {
        points_txt.push_str(&format!("{} {} {} {} 128 128 128 0\n", i + 1, p.x, p.y, p.z));
    }

    error::create_dir(&images_dir)?;
    for (img, name) in scene.images.iter().zip(&file_names) {
        error::write_file(&images_dir.join(name), &img.to_png())?;
    }
    // The model last, so it never lists images that are not written yet.
    error::create_dir(&model)?;
    error::write_file(&model.join("cameras.txt"), cameras_txt.as_bytes())?;
    error::write_file(&model.join("images.txt"), images_txt.as_bytes())?;
    error::write_file(&model.join("points3D.txt"), points_txt.as_bytes())?;
    Ok(())
}

/// One image record as stored, before its camera is looked up.
struct RawImage {
    id: u64,
    /// Hamilton quaternion (w, x, y, z) of the world-to-camera rotation.
    q: [f64; 4],
    /// World-to-camera translation.
    t: [f64; 3],
    camera_id: u64,
    name: String,
    /// Where the record is, for errors ("line 5", "image 3 of 10").
    at: String,
}

/// One model part (`cameras`, `images` or `points3D`) and which encoding is read.
struct Part {
    stem: &'static str,
    path: PathBuf,
    binary: bool,
    /// Both encodings exist.
    both: bool,
}

/// The file of one model part. Binary is preferred, as COLMAP's own readers do.
fn part_file(model: &Path, stem: &'static str) -> Option<Part> {
    let bin = model.join(format!("{stem}.bin"));
    let txt = model.join(format!("{stem}.txt"));
    match (bin.is_file(), txt.is_file()) {
        (true, both) => Some(Part { stem, path: bin, binary: true, both }),
        (false, true) => Some(Part { stem, path: txt, binary: false, both: false }),
        (false, false) => None,
    }
}

fn is_model_dir(dir: &Path) -> bool {
    let has = |stem: &str| dir.join(format!("{stem}.bin")).is_file() || dir.join(format!("{stem}.txt")).is_file();
    has("cameras") && has("images")
}

/// The model folder of a dataset folder, a model folder, or one of a model's files.
fn find_model_dir(path: &Path) -> Option<PathBuf> {
    if path.is_file() {
        let stem = path.file_stem()?.to_str()?;
        let ext = path.extension()?.to_str()?;
        if !["cameras", "images", "points3D"].contains(&stem) || !["txt", "bin"].contains(&ext) {
            return None;
        }
        return path.parent().filter(|d| is_model_dir(d)).map(Path::to_path_buf);
    }
    if !path.is_dir() {
        return None;
    }
    MODEL_DIRS
        .iter()
        .map(|sub| if sub.is_empty() { path.to_path_buf() } else { path.join(sub) })
        .find(|d| is_model_dir(d))
}

/// The images folder: `images/` in the given folder, else the nearest one at or up to
/// three levels above the model (`PATH/colmap/sparse/0` → `PATH/images`). When none exists
/// the first candidate is returned, so the loader's error names a sensible path.
fn find_images_dir(path: &Path, model: &Path) -> PathBuf {
    let mut candidates = Vec::new();
    if path.is_dir() {
        candidates.push(path.join("images"));
    }
    candidates.extend(model.ancestors().take(4).map(|d| d.join("images")));
    match candidates.iter().find(|d| d.is_dir()) {
        Some(d) => d.clone(),
        None => candidates.swap_remove(0),
    }
}

/// A frame name from an image name: the extension dropped, folder separators turned into
/// `_` so the name can be used in file names.
fn frame_name(image_name: &str) -> String {
    let p = Path::new(image_name);
    let stem = match p.extension() {
        Some(_) => p.with_extension(""),
        None => p.to_path_buf(),
    };
    stem.to_string_lossy().replace(['/', '\\'], "_")
}

/// PNG file names for the writer: the frame names made safe and unique.
fn image_file_names(scene: &Scene) -> Vec<String> {
    let mut used = HashSet::new();
    scene
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let mut stem: String =
                f.name.chars().map(|c| if c == '/' || c == '\\' || c.is_whitespace() { '_' } else { c }).collect();
            if stem.is_empty() || stem.starts_with('.') || used.contains(&stem) {
                stem = format!("{stem}_{i:05}");
            }
            used.insert(stem.clone());
            format!("{stem}.png")
        })
        .collect()
}

fn image_pose(img: &RawImage) -> std::result::Result<Pose, String> {
    let [w, x, y, z] = img.q;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(format!("quaternion ({w}, {x}, {y}, {z}) is not a rotation"));
    }
    let r = geom::pose::quat_to_mat(w, x, y, z);
    Pose::from_w2c(r, DVec3::from_array(img.t)).map_err(|e| e.to_string())
}

/// Intrinsics of a camera from its model name and parameters.
fn camera_intrinsics(model: &str, p: &[f64], width: u32, height: u32) -> std::result::Result<Intrinsics, String> {
    let Some(&(_, count)) = CAMERA_MODELS.iter().find(|(name, _)| *name == model) else {
        return Err(format!("unknown camera model '{model}' (supported: {SUPPORTED})"));
    };
    let radial = |k1: f64, k2: f64| Distortion { k1, k2, ..Distortion::NONE };
    let mut fisheye = None;
    let (fx, fy, cx, cy, distortion) = match model {
        "SIMPLE_PINHOLE" | "PINHOLE" | "SIMPLE_RADIAL" | "RADIAL" | "OPENCV" | "OPENCV_FISHEYE" if p.len() != count => {
            return Err(format!("camera model {model} takes {count} parameters, found {}", p.len()));
        }
        "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], Distortion::NONE),
        "PINHOLE" => (p[0], p[1], p[2], p[3], Distortion::NONE),
        // COLMAP's radial models are OpenCV's radial terms without the tangential ones.
        "SIMPLE_RADIAL" => (p[0], p[0], p[1], p[2], radial(p[3], 0.0)),
        "RADIAL" => (p[0], p[0], p[1], p[2], radial(p[3], p[4])),
        "OPENCV" => (p[0], p[1], p[2], p[3], Distortion { k1: p[4], k2: p[5], p1: p[6], p2: p[7], k3: 0.0 }),
        "OPENCV_FISHEYE" => {
            fisheye = Some(Fisheye { k1: p[4], k2: p[5], k3: p[6], k4: p[7] });
            (p[0], p[1], p[2], p[3], Distortion::NONE)
        }
        other => {
            return Err(format!(
                "camera model {other} is not supported (supported: {SUPPORTED}); undistort the images with \
                 `colmap image_undistorter`, which writes a PINHOLE model"
            ))
        }
    };
    let k = Intrinsics { fx, fy, cx, cy, width, height, distortion, fisheye };
    k.validate().map_err(|e| format!("bad intrinsics: {e}"))?;
    k.check_plausible()?;
    Ok(k)
}

fn parse_int<T: std::str::FromStr>(s: &str, path: &Path, line_no: usize, what: &str) -> Result<T> {
    s.parse().map_err(|_| DataError::invalid(path, format!("line {line_no}: {what} '{s}' is not a valid integer")))
}

fn read_cameras_text(path: &Path) -> Result<BTreeMap<u64, Intrinsics>> {
    let text = error::read_text(path)?;
    let mut cameras = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() < 4 {
            return Err(DataError::invalid(
                path,
                format!("line {line_no}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], found '{line}'"),
            ));
        }
        let id: u64 = parse_int(tok[0], path, line_no, "camera id")?;
        let width: u32 = parse_int(tok[2], path, line_no, "width")?;
        let height: u32 = parse_int(tok[3], path, line_no, "height")?;
        let params = parse_numbers(&tok[4..].join(" "), path, line_no)?;
        let k = camera_intrinsics(tok[1], &params, width, height)
            .map_err(|msg| DataError::invalid(path, format!("line {line_no}: camera {id}: {msg}")))?;
        if cameras.insert(id, k).is_some() {
            return Err(DataError::invalid(path, format!("line {line_no}: camera id {id} appears twice")));
        }
    }
    Ok(cameras)
}

/// Splits off the first whitespace-separated token.
fn next_token(s: &str) -> (&str, &str) {
    let s = s.trim_start();
    let end = s.find(char::is_whitespace).unwrap_or(s.len());
    (&s[..end], &s[end..])
}

fn read_images_text(path: &Path) -> Result<Vec<RawImage>> {
    let text = error::read_text(path)?;
    let mut lines = text.lines().enumerate();
    let mut images = Vec::new();
    while let Some((i, line)) = lines.next() {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut rest = line;
        let mut tok = [""; 9];
        for t in tok.iter_mut() {
            (*t, rest) = next_token(rest);
        }
        // The name is the rest of the line, so names with spaces survive.
        let name = rest.trim();
        if name.is_empty() {
            return Err(DataError::invalid(
                path,
                format!("line {line_no}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, found '{line}'"),
            ));
        }
        let id: u64 = parse_int(tok[0], path, line_no, "image id")?;
        let v = parse_numbers(&tok[1..8].join(" "), path, line_no)?;
        let camera_id: u64 = parse_int(tok[8], path, line_no, "camera id")?;
        // The next line lists the image's 2D points, possibly none. They are not needed, but
        // counting them catches a file whose empty points lines were dropped, which would
        // otherwise silently lose every second image.
        if let Some((j, points)) = lines.next() {
            let n = points.split_whitespace().count();
            if n % 3 != 0 {
                return Err(DataError::invalid(
                    path,
                    format!(
                        "line {}: expected the 2D points of image '{name}' (X Y POINT3D_ID triples, or an empty line), \
                         found {n} values; \
                         every image takes two lines",
                        j + 1
                    ),
                ));
            }
        }
        images.push(RawImage {
            id,
            q: [v[0], v[1], v[2], v[3]],
            t: [v[4], v[5], v[6]],
            camera_id,
            name: name.to_string(),
            at: format!("line {line_no}"),
        });
    }
    Ok(images)
}

fn read_points_text(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<DVec3>> {
    let text = error::read_text(path)?;
    let mut points = Vec::new();
    let mut non_finite = 0usize;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let tok: Vec<&str> = line.split_whitespace().take(8).collect();
        if tok.len() < 8 {
            return Err(DataError::invalid(
                path,
                format!("line {line_no}: expected POINT3D_ID X Y Z R G B ERROR TRACK[], found '{line}'"),
            ));
        }
        let xyz = parse_numbers(&tok[1..4].join(" "), path, line_no)?;
        push_point(&mut points, &mut non_finite, DVec3::new(xyz[0], xyz[1], xyz[2]));
    }
    warn_non_finite(path, non_finite, warnings);
    Ok(points)
}

fn push_point(points: &mut Vec<DVec3>, non_finite: &mut usize, p: DVec3) {
    if p.is_finite() {
        points.push(p);
    } else {
        *non_finite += 1;
    }
}

fn warn_non_finite(path: &Path, n: usize, warnings: &mut Vec<String>) {
    if n > 0 {
        warnings.push(format!("{}: skipped {n} points with non-finite coordinates", path.display()));
    }
}

/// A little-endian reader over a binary model file; every read returns `None` past the end.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n)?;
        let s = self.bytes.get(self.pos..end)?;
        self.pos = end;
        Some(s)
    }

    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }

    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }

    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }

    fn f64s<const N: usize>(&mut self) -> Option<[f64; N]> {
        let mut v = [0.0; N];
        for x in v.iter_mut() {
            *x = self.f64()?;
        }
        Some(v)
    }

    /// Skips `count` records of `size` bytes.
    fn skip(&mut self, count: u64, size: usize) -> Option<()> {
        let n = usize::try_from(count).ok()?.checked_mul(size)?;
        self.take(n).map(|_| ())
    }

    /// A null-terminated string, without the terminator.
    fn c_str(&mut self) -> Option<&'a [u8]> {
        let len = self.bytes.get(self.pos..)?.iter().position(|&b| b == 0)?;
        let s = self.take(len)?;
        self.pos += 1;
        Some(s)
    }

    fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// Capacity for `count` records of at least `min_size` bytes: no more than could fit,
    /// so a corrupt count cannot ask for an absurd allocation.
    fn capacity(&self, count: u64, min_size: usize) -> usize {
        usize::try_from(count).unwrap_or(usize::MAX).min(self.remaining() / min_size.max(1))
    }
}

fn truncated(path: &Path, what: &str, len: usize) -> DataError {
    DataError::invalid(
        path,
        format!("truncated or corrupt: {what} runs past the end of the file ({len} bytes){REEXPORT_HINT}"),
    )
}

fn read_count(r: &mut Reader, path: &Path, what: &str) -> Result<u64> {
    r.u64().ok_or_else(|| truncated(path, &format!("the number of {what}"), r.bytes.len()))
}

fn warn_trailing(r: &Reader, path: &Path, warnings: &mut Vec<String>) {
    if r.remaining() > 0 {
        warnings.push(format!(
            "{}: {} unexpected bytes after the last record; the file may be damaged",
            path.display(),
            r.remaining()
        ));
    }
}

fn read_cameras_bin(path: &Path) -> Result<BTreeMap<u64, Intrinsics>> {
    let bytes = error::read_file(path)?;
    let mut r = Reader { bytes: &bytes, pos: 0 };
    let n = read_count(&mut r, path, "cameras")?;
    let mut cameras = BTreeMap::new();
    for k in 0..n {
        let start = r.pos;
        let at = || format!("camera {} of {n} (at byte {start})", k + 1);
        let header = (|| Some((r.u32()?, r.u32()?, r.u64()?, r.u64()?)))();
        let (id, model_id, width, height) = header.ok_or_else(|| truncated(path, &at(), bytes.len()))?;
        let Some(&(model, count)) = usize::try_from(model_id).ok().and_then(|i| CAMERA_MODELS.get(i)) else {
            return Err(DataError::invalid(
                path,
                format!("{}: unknown camera model id {model_id} (supported: {SUPPORTED})", at()),
            ));
        };
        let size = |v: u64| u32::try_from(v).ok().filter(|&v| v > 0);
        let (Some(width), Some(height)) = (size(width), size(height)) else {
            return Err(DataError::invalid(
                path,
                format!("{}: camera {id} has an invalid image size {width}×{height}", at()),
            ));
        };
        let mut params = Vec::with_capacity(count);
        for _ in 0..count {
            params.push(r.f64().ok_or_else(|| truncated(path, &at(), bytes.len()))?);
        }
        let k = camera_intrinsics(model, &params, width, height)
            .map_err(|msg| DataError::invalid(path, format!("{}: camera {id}: {msg}", at())))?;
        if cameras.insert(u64::from(id), k).is_some() {
            return Err(DataError::invalid(path, format!("{}: camera id {id} appears twice", at())));
        }
    }
    Ok(cameras)
}

fn read_images_bin(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<RawImage>> {
    let bytes = error::read_file(path)?;
    let mut r = Reader { bytes: &bytes, pos: 0 };
    let n = read_count(&mut r, path, "images")?;
    // id, quaternion, translation, camera id, empty name, point count.
    const MIN_RECORD: usize = 4 + 7 * 8 + 4 + 1 + 8;
    let mut images = Vec::with_capacity(r.capacity(n, MIN_RECORD));
    for k in 0..n {
        let start = r.pos;
        let at = format!("image {} of {n} (at byte {start})", k + 1);
        let record = (|| {
            let id = r.u32()?;
            let q = r.f64s::<4>()?;
            let t = r.f64s::<3>()?;
            let camera_id = r.u32()?;
            let name = r.c_str()?;
            // Each 2D point is x, y (f64) and a point3D id (i64).
            let num_points = r.u64()?;
            r.skip(num_points, 24)?;
            Some((id, q, t, camera_id, name))
        })();
        let (id, q, t, camera_id, name) = record.ok_or_else(|| truncated(path, &at, bytes.len()))?;
        let name = std::str::from_utf8(name)
            .map_err(|_| DataError::invalid(path, format!("{at}: the image name is not valid UTF-8")))?
            .to_string();
        if name.is_empty() {
            return Err(DataError::invalid(path, format!("{at}: the image name is empty")));
        }
        images.push(RawImage { id: u64::from(id), q, t, camera_id: u64::from(camera_id), name, at });
    }
    warn_trailing(&r, path, warnings);
    Ok(images)
}

fn read_points_bin(path: &Path, warnings: &mut Vec<String>) -> Result<Vec<DVec3>> {
    let bytes = error::read_file(path)?;
    let mut r = Reader { bytes: &bytes, pos: 0 };
    let n = read_count(&mut r, path, "points")?;
    // id, xyz, rgb, error, track length.
    const MIN_RECORD: usize = 8 + 24 + 3 + 8 + 8;
    let mut points = Vec::with_capacity(r.capacity(n, MIN_RECORD));
    let mut non_finite = 0usize;
    for k in 0..n {
        let start = r.pos;
        let record = (|| {
            r.u64()?;
            let xyz = r.f64s::<3>()?;
            r.take(3)?;
            r.f64()?;
            // Each track element is an image id and a point2D index (i32 each).
            let track_len = r.u64()?;
            r.skip(track_len, 8)?;
            Some(xyz)
        })();
        let xyz =
            record.ok_or_else(|| truncated(path, &format!("point {} of {n} (at byte {start})", k + 1), bytes.len()))?;
        push_point(&mut points, &mut non_finite, DVec3::from_array(xyz));
    }
    warn_trailing(&r, path, warnings);
    warn_non_finite(path, non_finite, warnings);
    Ok(points)
}

#[cfg(test)]
#[path = "colmap_tests.rs"]
mod tests;
