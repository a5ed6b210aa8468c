//! NeRF-synthetic / instant-ngp / nerfstudio `transforms*.json`.
//!
//! Camera parameters may be global or per frame: `fl_x fl_y cx cy w h`, or
//! `camera_angle_x` (and optionally `camera_angle_y`) with the principal point at the image
//! centre; `camera_model` PINHOLE / SIMPLE_PINHOLE / OPENCV with OpenCV distortion
//! `k1 k2 p1 p2` (`k3` too), or OPENCV_FISHEYE with `k1 k2 k3 k4` (OpenCV's equidistant
//! fisheye, [`geom::Fisheye`]); other models are refused by name; `aabb_scale`. Poses
//! (`transform_matrix`) are camera-to-world in the OpenGL/Blender convention and are
//! converted to OpenCV here. `file_path` is relative to the JSON file, with or without an
//! extension (NeRF-synthetic writes `./train/r_0`). A folder holding `transforms_train.json`,
//! `transforms_val.json` and `transforms_test.json` is read as one scene with those splits;
//! a single `transforms.json` is all training frames (the loader then holds out every
//! N-th view). RGBA images are composited on the background when decoded.
//!
//! Cues: instant-ngp's `depth_path` with `integer_depth_scale` (world units per stored
//! integer) and nerfstudio's `depth_file_path` with `depth_unit_scale_factor` (metres per
//! stored unit, 1e-3 unless given: millimetres) are read as metric z-depth, a `.npy` depth
//! file as floats times that factor, any other as a 16-bit PNG; `mask_path` (non-zero =
//! foreground: nerfstudio's pixels to train on); `normal_path` (this project's extension).
//!
//! nerfstudio's `ply_file_path` (the sparse points `ns-process-data` writes) is read into
//! [`Scene::points`], which bound the scene as COLMAP's points do. The points and poses of
//! the file are already in the frame `applied_transform` (and `applied_scale`) took them to
//! from the original reconstruction; nerfstudio keeps that transform only to export results
//! back to the original frame, which this project does not do, so it is checked to be a
//! 3×4 (or 4×4) matrix and otherwise not used.

use crate::error::{DataError, Result};
use crate::formats::{check_intrinsics, json_number, pose_from_c2w, read_json_object, resolve_image_path};
use crate::scene::{DepthEncoding, DepthKind, DepthSource, Format, Frame, Scene, Split};
use geom::{Convention, Distortion, Fisheye, Intrinsics};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// The largest image side a frame's `w` / `h` may declare.
const MAX_IMAGE_SIDE: f64 = 65535.0;

/// The largest `aabb_scale` instant-ngp renders (its cascades end there).
const MAX_AABB_SCALE: f64 = 128.0;

/// How far the declared box's half-size may fall below, or rise above, the cameras' median
/// distance from its centre before it is refused as absurd for them.
const BOX_TO_CAMERAS: f64 = 1e3;

/// The camera models of nerfstudio's `camera_model` this loader implements: pinhole with
/// OpenCV's radial-tangential distortion (`k1 k2 p1 p2`, `k3`) or none, and OpenCV's fisheye.
const CAMERA_MODELS: [&str; 4] = ["PINHOLE", "SIMPLE_PINHOLE", "OPENCV", FISHEYE_MODEL];

/// nerfstudio's name for OpenCV's fisheye model (`k1 k2 k3 k4`).
const FISHEYE_MODEL: &str = "OPENCV_FISHEYE";

/// nerfstudio's default `depth_unit_scale_factor`: depth stored in millimetres.
const NERFSTUDIO_DEPTH_UNIT: f64 = 1e-3;

/// The split files of a folder, in the order they are read.
const SPLIT_FILES: [(&str, Split); 4] = [
    ("transforms.json", Split::Train),
    ("transforms_train.json", Split::Train),
    ("transforms_val.json", Split::Val),
    ("transforms_test.json", Split::Test),
];

fn is_transforms_name(p: &Path) -> bool {
    p.file_name().and_then(|n| n.to_str()).map(|n| n.starts_with("transforms") && n.ends_with(".json")).unwrap_or(false)
}

pub fn detect(path: &Path) -> bool {
    if path.is_file() {
        return is_transforms_name(path);
    }
    SPLIT_FILES.iter().any(|(name, _)| path.join(name).is_file())
}

/// The JSON files to read with their splits.
fn files(path: &Path) -> Vec<(PathBuf, Split)> {
    if path.is_file() {
        let split = match path.file_name().and_then(|n| n.to_str()) {
            Some("transforms_val.json") => Split::Val,
            Some("transforms_test.json") => Split::Test,
            _ => Split::Train,
        };
        return vec![(path.to_path_buf(), split)];
    }
    if path.join("transforms.json").is_file() {
        return vec![(path.join("transforms.json"), Split::Train)];
    }
    SPLIT_FILES[1..].iter().map(|(n, s)| (path.join(n), *s)).filter(|(p, _)| p.is_file()).collect()
}

/// A number from the frame's object, falling back to the file's top level.
fn number(
    frame: &Map<String, Value>,
    top: &Map<String, Value>,
    key: &str,
    path: &Path,
    name: &str,
) -> Result<Option<f64>> {
    let whose = format!("frame {name}");
    match json_number(frame, key, path, &whose)? {
        Some(v) => Ok(Some(v)),
        None => json_number(top, key, path, &whose),
    }
}

/// A 4×4 (or 3×4, completed with `0 0 0 1`) matrix of rows; `whose` and `key` name it in errors.
fn matrix(v: &Value, path: &Path, whose: &str, key: &str) -> Result<glam::DMat4> {
    let bad = || DataError::invalid(path, format!("{whose}: '{key}' must be a 4×4 (or 3×4) array of numbers"));
    let rows = v.as_array().ok_or_else(bad)?;
    if rows.len() != 4 && rows.len() != 3 {
        return Err(bad());
    }
    let mut m = [[0.0, 0.0, 0.0, 1.0]; 4];
    for (r, row) in rows.iter().enumerate() {
        let row = row.as_array().filter(|r| r.len() == 4).ok_or_else(bad)?;
        for (c, x) in row.iter().enumerate() {
            // JSON has no NaN; null stands in for it in files written by some tools.
            m[r][c] = match x {
                Value::Null => f64::NAN,
                x => x.as_f64().ok_or_else(bad)?,
            };
        }
    }
    Ok(glam::DMat4::from_cols_array_2d(&m).transpose())
}

/// instant-ngp's scene cube in the world frame. instant-ngp maps a world point `x` to
/// `cycle(x·scale + offset)` (`scale` 0.33 and `offset` (0.5, 0.5, 0.5) unless the file
/// gives them; `cycle` permutes the axes) and renders the cube of side `aabb_scale` centred
/// at (0.5, 0.5, 0.5); a cube centred there is unchanged by the permutation, so in the
/// world frame it is centred at `(0.5 − offset)/scale` with half-side `aabb_scale/(2·scale)`.
fn ngp_box(top: &Map<String, Value>, aabb_scale: f64, json_path: &Path) -> Result<geom::Aabb> {
    let scale = top.get("scale").and_then(Value::as_f64).unwrap_or(0.33);
    let offset = match top.get("offset") {
        None => [0.5; 3],
        Some(v) => {
            let a: Vec<f64> = v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default();
            if a.len() != 3 {
                return Err(DataError::invalid(json_path, "'offset' must be an array of three numbers"));
            }
            [a[0], a[1], a[2]]
        }
    };
    if aabb_scale > MAX_AABB_SCALE {
        return Err(DataError::invalid(
            json_path,
            format!(
                "'aabb_scale' = {aabb_scale}: instant-ngp takes 1 to {MAX_AABB_SCALE} (a power of two) and caps it there"
            ),
        ));
    }
    let finite_offset = offset.iter().all(|v| v.is_finite());
    if !(scale.is_finite() && scale > 0.0 && aabb_scale.is_finite() && aabb_scale > 0.0 && finite_offset) {
        return Err(DataError::invalid(
            json_path,
            format!("'aabb_scale' ({aabb_scale}) and 'scale' ({scale}) must be positive and 'offset' finite"),
        ));
    }
    let center = (glam::DVec3::splat(0.5) - glam::DVec3::from_array(offset)) / scale;
    Ok(geom::Aabb::from_center_half(center, glam::DVec3::splat(0.5 * aabb_scale / scale)))
}

/// The nerfstudio `camera_model` given, if any, refusing by name one this loader does not
/// implement: reading another model's coefficients as these would give wrong rays without
/// a word.
fn camera_model<'a>(model: Option<&'a Value>, json_path: &Path, whose: &str) -> Result<Option<&'a str>> {
    let name = match model {
        None | Some(Value::Null) => return Ok(None),
        Some(Value::String(s)) => s.as_str(),
        Some(other) => {
            return Err(DataError::invalid(json_path, format!("{whose}: 'camera_model' must be a name, found {other}")))
        }
    };
    if CAMERA_MODELS.contains(&name) {
        return Ok(Some(name));
    }
    let why = if name.contains("FISHEYE") || name == "EQUIRECTANGULAR" {
        " (its coefficients are not OpenCV's radial-tangential ones, and reading them as such gives wrong rays)"
    } else {
        ""
    };
    Err(DataError::invalid(
        json_path,
        format!(
            "{whose}: 'camera_model' {name} is not supported{why}; this loader reads {}: undistort the images \
             to a pinhole camera first (e.g. `colmap image_undistorter`)",
            CAMERA_MODELS.join(", ")
        ),
    ))
}

/// Refuses a declared box (instant-ngp's `aabb_scale` cube) absurdly small or large for the
/// cameras: its half-size against their median distance from its centre.
fn check_declared_box(scene: &Scene, json_path: &Path) -> Result<()> {
    let (Some(b), Some(s)) = (scene.declared_bounds, scene.aabb_scale) else { return Ok(()) };
    let mut dist: Vec<f64> = scene.frames.iter().map(|f| (f.pose.center() - b.center()).length()).collect();
    if dist.is_empty() {
        return Ok(());
    }
    dist.sort_by(|a, b| a.total_cmp(b));
    let median = dist[dist.len() / 2];
    let half = 0.5 * b.extent().max_element();
    if median > 0.0 && (half * BOX_TO_CAMERAS < median || half > BOX_TO_CAMERAS * median) {
        let size = if half < median { "small" } else { "large" };
        return Err(DataError::invalid(
            json_path,
            format!(
                "'aabb_scale' = {s} declares a box {:e} wide, absurdly {size} for cameras a median {median:.3} \
                 from its centre (more than {BOX_TO_CAMERAS} times off)",
                2.0 * half
            ),
        ));
    }
    Ok(())
}

/// The lens of a frame: OpenCV's radial-tangential distortion, or OpenCV's fisheye for
/// OPENCV_FISHEYE. Coefficients of the other model are refused rather than dropped.
fn lens(
    num: &dyn Fn(&str) -> Result<Option<f64>>,
    fisheye: bool,
    json_path: &Path,
    name: &str,
) -> Result<(Distortion, Option<Fisheye>)> {
    let (kept, foreign): (&[&str], &[&str]) =
        if fisheye { (&["k1", "k2", "k3", "k4"], &["p1", "p2"]) } else { (&["k1", "k2", "p1", "p2", "k3"], &["k4"]) };
    for key in foreign {
        if num(key)?.is_some_and(|v| v != 0.0) {
            let model = if fisheye { FISHEYE_MODEL } else { "the pinhole models" };
            return Err(DataError::invalid(
                json_path,
                format!("frame {name}: '{key}' is not a coefficient of {model} (which take {})", kept.join(" ")),
            ));
        }
    }
    let c = |k: &str| Ok::<f64, DataError>(num(k)?.unwrap_or(0.0));
    if fisheye {
        Ok((Distortion::NONE, Some(Fisheye { k1: c("k1")?, k2: c("k2")?, k3: c("k3")?, k4: c("k4")? })))
    } else {
        Ok((Distortion { k1: c("k1")?, k2: c("k2")?, p1: c("p1")?, p2: c("p2")?, k3: c("k3")? }, None))
    }
}

/// The depth file of a frame: nerfstudio's `depth_file_path` (metres per unit
/// `depth_unit_scale_factor`, default 1e-3), else instant-ngp's `depth_path` (world units per
/// integer `integer_depth_scale`, default 1e-3).
fn depth_source(
    f: &Map<String, Value>,
    top: &Map<String, Value>,
    base: &Path,
    json_path: &Path,
    name: &str,
) -> Result<Option<DepthSource>> {
    let path_of = |key: &str| match f.get(key).filter(|v| !v.is_null()) {
        None => Ok(None),
        Some(Value::String(p)) => Ok(Some(p.as_str())),
        Some(v) => Err(DataError::invalid(json_path, format!("frame {name}: '{key}' must be a path, found {v}"))),
    };
    let (path, key) = match (path_of("depth_file_path")?, path_of("depth_path")?) {
        (Some(p), _) => (p, "depth_unit_scale_factor"),
        (None, Some(p)) => (p, "integer_depth_scale"),
        (None, None) => return Ok(None),
    };
    let world_per_unit = match number(f, top, key, json_path, name)? {
        // The largest stored value, 65535, must still be a finite depth.
        Some(v) if !(v > 0.0 && v * 65535.0 < f32::MAX as f64) => {
            return Err(DataError::invalid(
                json_path,
                format!(
                    "frame {name}: '{key}' = {v} must be positive and small enough that a 16-bit depth is a finite \
                     number (world units per stored depth unit)"
                ),
            ))
        }
        v => v.unwrap_or(NERFSTUDIO_DEPTH_UNIT),
    };
    let path = resolve_image_path(&base.join(path));
    let is_npy = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let encoding = if is_npy { DepthEncoding::Npy { world_per_unit } } else { DepthEncoding::Png16 { world_per_unit } };
    Ok(Some(DepthSource { path, encoding, kind: DepthKind::Metric }))
}

/// nerfstudio's sparse points (`ply_file_path`, relative to the JSON file): the vertices of
/// a PLY file, in the frame of the poses.
fn read_ply_points(top: &Map<String, Value>, base: &Path, json_path: &Path) -> Result<Vec<glam::DVec3>> {
    let Some(v) = top.get("ply_file_path").filter(|v| !v.is_null()) else { return Ok(Vec::new()) };
    let rel = v
        .as_str()
        .ok_or_else(|| DataError::invalid(json_path, format!("'ply_file_path' must be a path, found {v}")))?;
    let ply = base.join(rel);
    if !ply.is_file() {
        return Err(DataError::invalid(
            &ply,
            format!("not found; {} names it as 'ply_file_path'", json_path.display()),
        ));
    }
    let cloud = geom::ply::read(&ply).map_err(|e| DataError::invalid(&ply, format!("'ply_file_path': {e}")))?;
    let points: Vec<glam::DVec3> =
        cloud.vertices.iter().map(|p| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(DataError::invalid(&ply, format!("vertex {i} is not finite: {}", points[i])));
    }
    Ok(points)
}

fn read_file(json_path: &Path, split: Split, scene: &mut Scene) -> Result<()> {
    let top = &read_json_object(json_path)?;
    let frames = top
        .get("frames")
        .and_then(Value::as_array)
        .ok_or_else(|| DataError::invalid(json_path, "missing the 'frames' array"))?;
    let base = json_path.parent().unwrap_or(Path::new("."));
    if let Some(s) = json_number(top, "aabb_scale", json_path, "the file")? {
        scene.aabb_scale = Some(s);
        scene.declared_bounds = Some(ngp_box(top, s, json_path)?);
    }
    if let Some(m) = top.get("applied_transform").filter(|m| !m.is_null()) {
        matrix(m, json_path, "the file", "applied_transform")?;
    }
    scene.points.extend(read_ply_points(top, base, json_path)?);
    let file_model = camera_model(top.get("camera_model"), json_path, "the file")?;
    for (i, fv) in frames.iter().enumerate() {
        let f =
            fv.as_object().ok_or_else(|| DataError::invalid(json_path, format!("frame {i} is not a JSON object")))?;
        let model = camera_model(f.get("camera_model"), json_path, &format!("frame {i}"))?.or(file_model);
        let file_path = f
            .get("file_path")
            .and_then(Value::as_str)
            .ok_or_else(|| DataError::invalid(json_path, format!("frame {i} has no 'file_path'")))?;
        let name =
            Path::new(file_path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| i.to_string());
        let image_path = resolve_image_path(&base.join(file_path));
        let num = |k: &str| number(f, top, k, json_path, &name);
        let (w, h) = match (num("w")?, num("h")?) {
            (Some(w), Some(h)) => {
                let size_ok = |v: f64| (1.0..=MAX_IMAGE_SIDE).contains(&v) && v.fract() == 0.0;
                if !size_ok(w) || !size_ok(h) {
                    return Err(DataError::invalid(
                        json_path,
                        format!("frame {name}: image size {w}×{h} (w × h) is not a whole number of pixels in 1..={MAX_IMAGE_SIDE}"),
                    ));
                }
                (w as u32, h as u32)
            }
            _ => crate::image::image_size(&image_path)?,
        };
        // A field of view must lie strictly between 0 and π radians (180°).
        let angle = |k: &str| -> Result<Option<f64>> {
            match num(k)? {
                Some(a) if !(a > 0.0 && a < std::f64::consts::PI) => Err(DataError::invalid(
                    json_path,
                    format!("frame {name}: '{k}' = {a} is not a field of view in radians (0 < angle < π)"),
                )),
                other => Ok(other),
            }
        };
        let fx = match (num("fl_x")?, angle("camera_angle_x")?) {
            (Some(fx), _) => fx,
            (None, Some(a)) => 0.5 * w as f64 / (0.5 * a).tan(),
            (None, None) => {
                return Err(DataError::invalid(
                    json_path,
                    format!("frame {name}: no focal length ('fl_x' or 'camera_angle_x')"),
                ))
            }
        };
        let fy = match (num("fl_y")?, angle("camera_angle_y")?) {
            (Some(fy), _) => fy,
            (None, Some(a)) => 0.5 * h as f64 / (0.5 * a).tan(),
            (None, None) => fx,
        };
        let (distortion, fisheye) = lens(&num, model == Some(FISHEYE_MODEL), json_path, &name)?;
        let intrinsics = Intrinsics {
            fx,
            fy,
            cx: num("cx")?.unwrap_or(0.5 * w as f64),
            cy: num("cy")?.unwrap_or(0.5 * h as f64),
            width: w,
            height: h,
            distortion,
            fisheye,
        };
        check_intrinsics(&intrinsics, json_path, &name)?;
        let m = f
            .get("transform_matrix")
            .ok_or_else(|| DataError::invalid(json_path, format!("frame {name} has no 'transform_matrix'")))?;
        let pose = pose_from_c2w(
            matrix(m, json_path, &format!("frame {name}"), "transform_matrix")?,
            Convention::OpenGl,
            json_path,
            &name,
        )?;
        let depth = depth_source(f, top, base, json_path, &name)?;
        let mask_path = f.get("mask_path").and_then(Value::as_str).map(|m| resolve_image_path(&base.join(m)));
        let normal_path = f.get("normal_path").and_then(Value::as_str).map(|m| base.join(m));
        scene.frames.push(Frame { name, image_path, intrinsics, pose, split, depth, normal_path, mask_path });
    }
    Ok(())
}

pub fn read(path: &Path) -> Result<Scene> {
    let files = files(path);
    if files.is_empty() {
        return Err(DataError::invalid(path, "no transforms*.json found"));
    }
    let mut scene = Scene::empty(Format::TransformsJson, path.to_path_buf(), Convention::OpenGl);
    let mut box_file = None;
    for (p, split) in &files {
        read_file(p, *split, &mut scene)?;
        if box_file.is_none() && scene.aabb_scale.is_some() {
            box_file = Some(p);
        }
    }
    if let Some(p) = box_file {
        check_declared_box(&scene, p)?;
    }
    Ok(scene)
}

/// Stored depth resolution of the writer: 0.1 mm per integer (a 16-bit PNG then reaches 6.5 m).
pub const WRITE_DEPTH_SCALE: f64 = 1e-4;

/// Writes a decoded scene as `transforms.json` with `rgb/NAME.png` and, where the scene has
/// them, `depth/NAME.png` (16-bit, `integer_depth_scale` world units per integer),
/// `normal/NAME.npy` (camera-space normals, (3, H, W) in [0, 1] as MonoSDF stores them;
/// per-frame key `normal_path`, our extension) and `mask/NAME.png` (key `mask_path`).
/// Camera parameters are written per frame, a fisheye's with `camera_model` OPENCV_FISHEYE.
pub fn write(scene: &Scene, dir: &Path) -> Result<()> {
    if !scene.is_decoded() {
        return Err(DataError::invalid(dir, "the scene must be decoded before it is written"));
    }
    crate::error::create_dir(&dir.join("rgb"))?;
    let has_depth = scene.depths.iter().any(|d| d.is_some());
    if has_depth {
        crate::error::create_dir(&dir.join("depth"))?;
    }
    let mut frames = Vec::with_capacity(scene.frames.len());
    for (i, f) in scene.frames.iter().enumerate() {
        let k = &f.intrinsics;
        let img = &scene.images[i];
        let rgb_rel = format!("rgb/{}.png", f.name);
        crate::error::write_file(&dir.join(&rgb_rel), &img.to_png())?;
        let c2w = f.pose.to_c2w(Convention::OpenGl);
        let rows: Vec<Vec<f64>> = (0..4).map(|r| c2w.row(r).to_array().to_vec()).collect();
        let mut o = serde_json::json!({
            "file_path": rgb_rel,
            "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height,
            "transform_matrix": rows,
        });
        let d = &k.distortion;
        let lens = match k.fisheye {
            Some(fe) => {
                serde_json::json!({ "camera_model": FISHEYE_MODEL, "k1": fe.k1, "k2": fe.k2, "k3": fe.k3, "k4": fe.k4 })
            }
            None => serde_json::json!({ "k1": d.k1, "k2": d.k2, "p1": d.p1, "p2": d.p2, "k3": d.k3 }),
        };
        if let (Value::Object(o), Value::Object(lens)) = (&mut o, lens) {
            o.extend(lens);
        }
        if let Some(Some(d)) = scene.depths.get(i) {
            let rel = format!("depth/{}.png", f.name);
            let data: Vec<u16> = d
                .data
                .iter()
                .map(|&v| {
                    if v == 0 {
                        0
                    } else {
                        ((v as f64 * d.world_per_unit / WRITE_DEPTH_SCALE).round() as u32).clamp(1, 65535) as u16
                    }
                })
                .collect();
            crate::error::write_file(&dir.join(&rel), &crate::image::depth_to_png(d.width, d.height, &data))?;
            o["depth_path"] = Value::from(rel);
        }
        if let Some(Some(nm)) = scene.normals.get(i) {
            let rel = format!("normal/{}.npy", f.name);
            crate::error::create_dir(&dir.join("normal"))?;
            crate::npy::write_npy_file(&dir.join(&rel), &crate::image::normals_to_npy(nm))?;
            o["normal_path"] = Value::from(rel);
        }
        if let Some(Some(m)) = scene.masks.get(i) {
            let rel = format!("mask/{}.png", f.name);
            crate::error::create_dir(&dir.join("mask"))?;
            let px: Vec<u8> = m.data.iter().map(|&v| if v != 0 { 255 } else { 0 }).collect();
            let png = crate::image::encode_png(&px, m.width, m.height, image::ExtendedColorType::L8);
            crate::error::write_file(&dir.join(&rel), &png)?;
            o["mask_path"] = Value::from(rel);
        }
        frames.push(o);
    }
    let mut top = serde_json::json!({ "frames": frames });
    if has_depth {
        top["integer_depth_scale"] = Value::from(WRITE_DEPTH_SCALE);
    }
    if let Some(s) = scene.aabb_scale {
        top["aabb_scale"] = Value::from(s);
    }
    let text = serde_json::to_string_pretty(&top).map_err(|e| DataError::invalid(dir, e.to_string()))?;
    crate::error::write_file(&dir.join("transforms.json"), text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::load::load;
    use crate::scene::LoadOptions;

    /// A fisheye of about 64° across the diagonal of the 32×24 fixture images.
    fn fisheye_camera() -> Intrinsics {
        Intrinsics {
            fisheye: Some(Fisheye { k1: -0.02, k2: 0.003, k3: -4e-4, k4: 1e-4 }),
            ..Intrinsics::pinhole(21.0, 21.5, 16.25, 11.75, W, H)
        }
    }

    fn edit(dir: &Path, f: impl FnOnce(&mut Value)) {
        let p = dir.join("transforms.json");
        let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, v.to_string()).unwrap();
    }

    #[test]
    fn opencv_fisheye_round_trips_and_gives_fisheye_rays() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = decoded_scene(Format::TransformsJson, &["a", "b", "c"], fisheye_camera(), false);
        write(&scene, tmp.path()).expect("write");
        let text = std::fs::read_to_string(tmp.path().join("transforms.json")).unwrap();
        assert!(text.contains("OPENCV_FISHEYE") && text.contains("\"k4\"") && !text.contains("\"p1\""), "{text}");
        let back = read(tmp.path()).expect("read");
        assert_same_cameras(&scene, &back);
        // The corner ray leaves at the fisheye's angle, not the pinhole's.
        let k = back.frames[0].intrinsics;
        let d = k.pixel_to_camera(glam::DVec2::ZERO);
        let angle = d.truncate().length().atan();
        let corner = glam::DVec2::new(k.cx / k.fx, k.cy / k.fy).length();
        assert!((k.fisheye.unwrap().theta_d(angle) - corner).abs() < 1e-9);
        assert!(angle > corner.atan() + 0.05, "{angle} vs pinhole {}", corner.atan());
        let loaded = load(tmp.path(), &LoadOptions::default()).expect("load");
        assert!(crate::inspect::Inspection::of(&loaded).to_string().contains("fisheye        k1 -0.020000"));
    }

    #[test]
    fn coefficients_of_the_other_model_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = decoded_scene(Format::TransformsJson, &["a", "b"], fisheye_camera(), false);
        write(&scene, tmp.path()).expect("write");
        edit(tmp.path(), |v| v["frames"][1]["p1"] = 0.01.into());
        let err = read(tmp.path()).expect_err("p1 of a fisheye").to_string();
        assert!(err.contains("frame b: 'p1' is not a coefficient of OPENCV_FISHEYE"), "{err}");
        edit(tmp.path(), |v| {
            for f in v["frames"].as_array_mut().unwrap() {
                f.as_object_mut().unwrap().remove("camera_model");
                f.as_object_mut().unwrap().remove("p1");
            }
        });
        let err = read(tmp.path()).expect_err("k4 of a pinhole").to_string();
        assert!(err.contains("frame a: 'k4' is not a coefficient of the pinhole models"), "{err}");
        // The camera model may be given once for the file.
        edit(tmp.path(), |v| v["camera_model"] = FISHEYE_MODEL.into());
        assert_same_cameras(&scene, &read(tmp.path()).expect("file-wide model"));
    }

    #[test]
    fn nerfstudio_depth_masks_sparse_points_and_applied_transform() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let scene = decoded_scene(
            Format::TransformsJson,
            &["a", "b", "c"],
            Intrinsics::pinhole(28.0, 28.0, 16.0, 12.0, W, H),
            true,
        );
        write(&scene, dir).expect("write");
        // nerfstudio's keys: millimetre depth PNGs (its default unit), one depth as .npy in
        // centimetres, masks, sparse points and the transform applied to the poses.
        write_mm_depth(&dir.join("depths/a.png"), scene.depths[0].as_ref().unwrap());
        write_mm_depth(&dir.join("depths/b.png"), scene.depths[1].as_ref().unwrap());
        let d = scene.depths[2].as_ref().unwrap();
        let cm: Vec<f32> = d.data.iter().map(|&v| (v as f64 * d.world_per_unit * 100.0) as f32).collect();
        crate::npy::write_npy_file(
            &dir.join("depths/c.npy"),
            &crate::npy::NpyArray::f32(vec![H as usize, W as usize], cm),
        )
        .unwrap();
        let mask = crate::image::Image8::new(W, H);
        write_image(&dir.join("masks/a.png"), &mask);
        let mut ply = String::from(
            "ply\nformat ascii 1.0\nelement vertex 30\nproperty float x\nproperty float y\nproperty float z\n\
             property uint8 red\nproperty uint8 green\nproperty uint8 blue\nend_header\n",
        );
        for i in 0..30 {
            ply.push_str(&format!("{} {} 0.5 10 20 30\n", i as f64 * 0.1, -(i as f64) * 0.05));
        }
        std::fs::write(dir.join("sparse_pc.ply"), ply).unwrap();
        edit(dir, |v| {
            let top = v.as_object_mut().unwrap();
            top.remove("integer_depth_scale");
            top.insert("ply_file_path".into(), "sparse_pc.ply".into());
            top.insert("applied_transform".into(), serde_json::json!([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1, 0]]));
            for (i, name) in ["a", "b", "c"].iter().enumerate() {
                let f = v["frames"][i].as_object_mut().unwrap();
                f.remove("depth_path");
                let ext = if i == 2 { "npy" } else { "png" };
                f.insert("depth_file_path".into(), format!("depths/{name}.{ext}").into());
            }
            v["frames"][0]["mask_path"] = "masks/a.png".into();
            v["frames"][2]["depth_unit_scale_factor"] = 0.01.into();
        });
        let back = read(dir).expect("read");
        assert_eq!(back.points.len(), 30);
        assert!((back.points[29] - glam::DVec3::new(2.9, -1.45, 0.5)).length() < 1e-6);
        assert_eq!(back.frames[0].mask_path.as_deref(), Some(dir.join("masks/a.png").as_path()));
        let enc: Vec<DepthEncoding> = back.frames.iter().map(|f| f.depth.as_ref().unwrap().encoding).collect();
        assert_eq!(
            enc,
            [
                DepthEncoding::Png16 { world_per_unit: 1e-3 },
                DepthEncoding::Png16 { world_per_unit: 1e-3 },
                DepthEncoding::Npy { world_per_unit: 0.01 }
            ]
        );
        assert_same_pixels(&scene, &back);
        let loaded = load(dir, &LoadOptions::default()).expect("load");
        assert!(loaded.masks[0].as_ref().is_some_and(|m| m.data.iter().all(|&v| v == 0)));
        assert_eq!(crate::inspect::Inspection::of(&loaded).sparse_points, 30);

        edit(dir, |v| v["applied_transform"] = serde_json::json!([[1, 0, 0]]));
        let err = read(dir).expect_err("bad applied_transform").to_string();
        assert!(err.contains("transforms.json") && err.contains("'applied_transform' must be a 4×4 (or 3×4)"), "{err}");
        edit(dir, |v| {
            v["applied_transform"] = Value::Null;
            v["ply_file_path"] = "missing.ply".into();
        });
        let err = read(dir).expect_err("missing ply").to_string();
        assert!(err.contains("missing.ply") && err.contains("not found"), "{err}");
        std::fs::write(
            dir.join("missing.ply"),
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n",
        )
        .unwrap();
        let err = read(dir).expect_err("bad ply").to_string();
        assert!(err.contains("missing.ply") && err.contains("lacks x, y or z"), "{err}");
        edit(dir, |v| {
            v["ply_file_path"] = Value::Null;
            v["frames"][1]["depth_unit_scale_factor"] = (-1.0).into();
        });
        let err = read(dir).expect_err("bad depth unit").to_string();
        assert!(err.contains("frame b: 'depth_unit_scale_factor' = -1 must be positive"), "{err}");
    }
}
