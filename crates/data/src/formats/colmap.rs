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
mod tests {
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
        assert_eq!(
            cameras.lines().filter(|l| !l.starts_with('#')).count(),
            2,
            "identical cameras are shared:\n{cameras}"
        );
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
        let images: Vec<_> = (0..6u32)
            .map(|i| (i + 1, [1.0, 0.0, 0.0, 0.0], [i as f64, 0.5, -2.0], i + 1, format!("im{i}.jpg")))
            .collect();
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
}
