//! NeRF-synthetic / instant-ngp `transforms*.json`.
//!
//! Camera parameters may be global or per frame: `fl_x fl_y cx cy w h`, or
//! `camera_angle_x` (and optionally `camera_angle_y`) with the principal point at the image
//! centre; OpenCV distortion `k1 k2 p1 p2` (`k3` too); `aabb_scale`. Poses
//! (`transform_matrix`) are camera-to-world in the OpenGL/Blender convention and are
//! converted to OpenCV here. `file_path` is relative to the JSON file, with or without an
//! extension (NeRF-synthetic writes `./train/r_0`). A folder holding `transforms_train.json`,
//! `transforms_val.json` and `transforms_test.json` is read as one scene with those splits;
//! a single `transforms.json` is all training frames (the loader then holds out every
//! N-th view). instant-ngp's optional `depth_path` with `integer_depth_scale` (world units
//! per stored integer) is read as metric depth; RGBA images are composited on the
//! background when decoded.

use crate::error::{read_text, DataError, Result};
use crate::formats::{check_intrinsics, pose_from_c2w, resolve_image_path};
use crate::scene::{DepthEncoding, DepthKind, DepthSource, Format, Frame, Scene, Split};
use geom::{Convention, Distortion, Intrinsics};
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
/// OpenCV's radial-tangential distortion (`k1 k2 p1 p2`, `k3`) or none.
const CAMERA_MODELS: [&str; 3] = ["PINHOLE", "SIMPLE_PINHOLE", "OPENCV"];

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
    match frame.get(key).or_else(|| top.get(key)) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_f64()
            .map(Some)
            .ok_or_else(|| DataError::invalid(path, format!("frame {name}: '{key}' must be a number, found {v}"))),
    }
}

fn matrix(v: &Value, path: &Path, name: &str) -> Result<glam::DMat4> {
    let bad = || {
        DataError::invalid(path, format!("frame {name}: 'transform_matrix' must be a 4×4 (or 3×4) array of numbers"))
    };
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

/// Refuses a nerfstudio `camera_model` other than those this loader implements, by name:
/// reading a fisheye's coefficients as OpenCV's would give wrong rays without a word.
fn check_camera_model(model: Option<&Value>, json_path: &Path, whose: &str) -> Result<()> {
    let name = match model {
        None | Some(Value::Null) => return Ok(()),
        Some(Value::String(s)) => s.as_str(),
        Some(other) => {
            return Err(DataError::invalid(json_path, format!("{whose}: 'camera_model' must be a name, found {other}")))
        }
    };
    if CAMERA_MODELS.contains(&name) {
        return Ok(());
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

fn read_file(json_path: &Path, split: Split, scene: &mut Scene) -> Result<()> {
    let text = read_text(json_path)?;
    let root: Value = serde_json::from_str(&text).map_err(|e| {
        DataError::invalid(json_path, format!("invalid JSON (line {}, column {}): {e}", e.line(), e.column()))
    })?;
    let top = root.as_object().ok_or_else(|| DataError::invalid(json_path, "the top level must be a JSON object"))?;
    let frames = top
        .get("frames")
        .and_then(Value::as_array)
        .ok_or_else(|| DataError::invalid(json_path, "missing the 'frames' array"))?;
    let base = json_path.parent().unwrap_or(Path::new("."));
    if let Some(s) = top.get("aabb_scale").and_then(Value::as_f64) {
        scene.aabb_scale = Some(s);
        scene.declared_bounds = Some(ngp_box(top, s, json_path)?);
    }
    let depth_scale = top.get("integer_depth_scale").and_then(Value::as_f64);
    check_camera_model(top.get("camera_model"), json_path, "the file")?;
    for (i, fv) in frames.iter().enumerate() {
        let f =
            fv.as_object().ok_or_else(|| DataError::invalid(json_path, format!("frame {i} is not a JSON object")))?;
        check_camera_model(f.get("camera_model"), json_path, &format!("frame {i}"))?;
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
        let distortion = Distortion {
            k1: num("k1")?.unwrap_or(0.0),
            k2: num("k2")?.unwrap_or(0.0),
            p1: num("p1")?.unwrap_or(0.0),
            p2: num("p2")?.unwrap_or(0.0),
            k3: num("k3")?.unwrap_or(0.0),
        };
        let intrinsics = Intrinsics {
            fx,
            fy,
            cx: num("cx")?.unwrap_or(0.5 * w as f64),
            cy: num("cy")?.unwrap_or(0.5 * h as f64),
            width: w,
            height: h,
            distortion,
        };
        check_intrinsics(&intrinsics, json_path, &name)?;
        let m = f
            .get("transform_matrix")
            .ok_or_else(|| DataError::invalid(json_path, format!("frame {name} has no 'transform_matrix'")))?;
        let pose = pose_from_c2w(matrix(m, json_path, &name)?, Convention::OpenGl, json_path, &name)?;
        let depth = match f.get("depth_path").and_then(Value::as_str) {
            Some(dp) => Some(DepthSource {
                path: resolve_image_path(&base.join(dp)),
                encoding: DepthEncoding::Png16 {
                    world_per_unit: match number(f, top, "integer_depth_scale", json_path, &name)?.or(depth_scale) {
                        Some(v) if !(v > 0.0) => {
                            return Err(DataError::invalid(
                                json_path,
                                format!("frame {name}: 'integer_depth_scale' = {v} must be positive (world units per depth integer)"),
                            ))
                        }
                        v => v.unwrap_or(0.001),
                    },
                },
                kind: DepthKind::Metric,
            }),
            None => None,
        };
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
/// Camera parameters are written per frame.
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
            "k1": k.distortion.k1, "k2": k.distortion.k2, "p1": k.distortion.p1, "p2": k.distortion.p2,
            "transform_matrix": rows,
        });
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
