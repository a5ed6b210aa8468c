//! IDR / NeuS / MonoSDF: `cameras.npz` (or NeuS's `cameras_sphere.npz`) holding, per frame
//! i, `world_mat_i` = K·[R|t] (world → pixels, OpenCV) and `scale_mat_i` (normalised →
//! world: the dataset's own normalisation, the same for every frame), with images
//! `NNNNNN_rgb.png` (MonoSDF) or `image/*.png` (IDR, NeuS) and optional cues:
//! `NNNNNN_depth.npy` (monocular depth in the normalised frame, scale and shift unknown),
//! `NNNNNN_normal.npy` ((3, H, W) camera-space normals stored in [0, 1]),
//! `NNNNNN_mask.npy` or `mask/*.png`.
//!
//! K and the pose are recovered from P = world_mat by an RQ decomposition of its left
//! 3×3 block (K upper-triangular with positive diagonal, R a rotation), as OpenCV's
//! `decomposeProjectionMatrix` and IDR's `load_K_Rt_from_P` do.

use crate::error::{DataError, Result};
use crate::formats::{check_intrinsics, list_dir, natural_key};
use crate::npy::{read_npz, write_npz, NpyArray, NpyData};
use crate::scene::{DepthEncoding, DepthKind, DepthSource, Format, Frame, Scene, Split};
use geom::{Convention, Intrinsics, Normalization, Pose};
use glam::{DMat3, DMat4, DVec3};
use std::path::{Path, PathBuf};

const CAMERA_FILES: [&str; 2] = ["cameras.npz", "cameras_sphere.npz"];

fn cameras_file(path: &Path) -> Option<PathBuf> {
    if path.is_file() {
        return path.extension().is_some_and(|e| e == "npz").then(|| path.to_path_buf());
    }
    CAMERA_FILES.iter().map(|n| path.join(n)).find(|p| p.is_file())
}

pub fn detect(path: &Path) -> bool {
    cameras_file(path).is_some()
}

/// Splits a 3×4 projection matrix into intrinsics (fx, fy, cx, cy, skew) and a
/// world-to-camera rotation and translation. Returns `None` when P is degenerate.
pub fn decompose_projection(p: &DMat4) -> Option<([f64; 5], DMat3, DVec3)> {
    let row = |r: usize| DVec3::new(p.row(r).x, p.row(r).y, p.row(r).z);
    let p4 = DVec3::new(p.row(0).w, p.row(1).w, p.row(2).w);
    let (mut m1, mut m2, mut m3, mut p4) = (row(0), row(1), row(2), p4);
    for attempt in 0..2 {
        let lambda = m3.length();
        if !(lambda > 1e-12) {
            return None;
        }
        let (a1, a2, a3) = (m1 / lambda, m2 / lambda, m3 / lambda);
        let r3 = a3;
        let cy = a2.dot(r3);
        let v2 = a2 - r3 * cy;
        let fy = v2.length();
        if !(fy > 1e-12) {
            return None;
        }
        let r2 = v2 / fy;
        let cx = a1.dot(r3);
        let skew = a1.dot(r2);
        let v1 = a1 - r3 * cx - r2 * skew;
        let fx = v1.length();
        if !(fx > 1e-12) {
            return None;
        }
        let r1 = v1 / fx;
        let r = DMat3::from_cols(r1, r2, r3).transpose(); // rows r1, r2, r3
        if r.determinant() < 0.0 && attempt == 0 {
            // P is defined up to scale: a negative scale flips the rotation's handedness.
            m1 = -m1;
            m2 = -m2;
            m3 = -m3;
            p4 = -p4;
            continue;
        }
        let k = DMat3::from_cols(DVec3::new(fx, 0.0, 0.0), DVec3::new(skew, fy, 0.0), DVec3::new(cx, cy, 1.0));
        let t = k.inverse() * (p4 / lambda);
        return Some(([fx, fy, cx, cy, skew], r, t));
    }
    None
}

/// Image files of the dataset, sorted naturally: MonoSDF `*_rgb.png` beside the cameras,
/// else the files of `image/`, `images/` or `rgb/`.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let sorted = |mut v: Vec<PathBuf>| {
        v.sort_by_key(|p| natural_key(&p.file_name().unwrap_or_default().to_string_lossy()));
        v
    };
    let rgb: Vec<PathBuf> = list_dir(dir)?
        .into_iter()
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.ends_with("_rgb.png") || n.ends_with("_rgb.jpg"))
        })
        .collect();
    if !rgb.is_empty() {
        return Ok(sorted(rgb));
    }
    for sub in ["image", "images", "rgb"] {
        let d = dir.join(sub);
        if d.is_dir() {
            let v: Vec<PathBuf> = list_dir(&d)?
                .into_iter()
                .filter(|p| {
                    p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| crate::formats::IMAGE_EXTENSIONS.contains(&e))
                })
                .collect();
            return Ok(sorted(v));
        }
    }
    Ok(Vec::new())
}

/// `dir/NNNNNN_rgb.png` → `dir/NNNNNN_{suffix}` when that file exists.
fn cue_beside(image: &Path, suffix: &str) -> Option<PathBuf> {
    let name = image.file_name()?.to_str()?;
    let stem = name.strip_suffix("_rgb.png").or_else(|| name.strip_suffix("_rgb.jpg"))?;
    let p = image.with_file_name(format!("{stem}_{suffix}"));
    p.is_file().then_some(p)
}

/// Every `scale_mat_i` must equal `scale_mat_0`: the scene has one normalisation, taken from
/// `scale_mat_0` (IDR, NeuS and MonoSDF write the same matrix for every frame). A frame
/// whose matrix differs would be put in another world frame; it is refused, not ignored.
fn check_scale_mats(arrays: &std::collections::BTreeMap<String, NpyArray>, n: usize, npz_path: &Path) -> Result<()> {
    let first = match arrays.get("scale_mat_0") {
        Some(s) => Some(s.to_mat4(npz_path, "scale_mat_0")?),
        None => None,
    };
    for i in 1..n {
        let key = format!("scale_mat_{i}");
        let Some(a) = arrays.get(&key) else { continue };
        let m = a.to_mat4(npz_path, &key)?;
        let Some(m0) = first else {
            return Err(DataError::invalid(npz_path, format!("{key} is given but scale_mat_0 is not")));
        };
        let (x, x0) = (m.to_cols_array(), m0.to_cols_array());
        let size = x0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let diff = x.iter().zip(&x0).fold(0.0f64, |a, (u, v)| a.max((u - v).abs()));
        if !(diff <= 1e-9 * size.max(1.0)) {
            return Err(DataError::invalid(
                npz_path,
                format!(
                    "{key} differs from scale_mat_0 (by up to {diff:e}): this loader normalises every frame by \
                     scale_mat_0, so frame {i} would be put in another world frame; write one scale_mat for all"
                ),
            ));
        }
    }
    Ok(())
}

pub fn read(path: &Path) -> Result<Scene> {
    let npz_path = cameras_file(path).ok_or_else(|| DataError::invalid(path, "no cameras.npz found"))?;
    let dir = npz_path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let arrays = read_npz(&npz_path)?;
    let mut n = 0;
    while arrays.contains_key(&format!("world_mat_{n}")) {
        n += 1;
    }
    if n == 0 {
        return Err(DataError::invalid(&npz_path, "no 'world_mat_0' entry: not an IDR/NeuS/MonoSDF camera file"));
    }
    let images = image_files(&dir)?;
    if images.len() != n {
        return Err(DataError::invalid(
            &npz_path,
            format!("{n} cameras (world_mat_0..{}) but {} images were found in {}", n - 1, images.len(), dir.display()),
        ));
    }
    let mut scene = Scene::empty(Format::IdrNpz, path.to_path_buf(), Convention::OpenCv);
    if let Some(s) = arrays.get("scale_mat_0") {
        let m = s.to_mat4(&npz_path, "scale_mat_0")?;
        let (sx, sy, sz) = (m.x_axis.x, m.y_axis.y, m.z_axis.z);
        let uniform = (sx - sy).abs() <= 1e-9 * sx.abs() && (sx - sz).abs() <= 1e-9 * sx.abs();
        if !(sx > 0.0) || !uniform || m.to_cols_array().iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(
                &npz_path,
                "scale_mat_0 must be a uniform positive scale plus a translation",
            ));
        }
        scene.normalization = Normalization { center: m.w_axis.truncate(), scale: 1.0 / sx };
        scene.normalization_source =
            format!("{} scale_mat_0", npz_path.file_name().unwrap_or_default().to_string_lossy());
    }
    check_scale_mats(&arrays, n, &npz_path)?;
    let depth_world_per_unit = 1.0 / scene.normalization.scale;
    let mask_dir = dir.join("mask");
    let mask_files = if mask_dir.is_dir() { list_dir(&mask_dir)? } else { Vec::new() };
    for (i, image_path) in images.into_iter().enumerate() {
        let name = format!("{i}");
        let p = arrays[&format!("world_mat_{i}")].to_mat4(&npz_path, &format!("world_mat_{i}"))?;
        if p.to_cols_array().iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(&npz_path, format!("world_mat_{i} contains a non-finite number")));
        }
        let ([fx, fy, cx, cy, skew], r, t) = decompose_projection(&p).ok_or_else(|| {
            DataError::invalid(&npz_path, format!("world_mat_{i} is not a valid projection matrix (singular)"))
        })?;
        if skew.abs() > 1e-6 * fx {
            scene.warnings.push(format!("world_mat_{i}: skew {skew:.3} ignored"));
        }
        let pose = Pose::from_w2c(r, t).map_err(|e| DataError::invalid(&npz_path, format!("world_mat_{i}: {e}")))?;
        let (w, h) = crate::image::image_size(&image_path)?;
        let intrinsics = Intrinsics::pinhole(fx, fy, cx, cy, w, h);
        check_intrinsics(&intrinsics, &npz_path, &name)?;
        let depth = cue_beside(&image_path, "depth.npy").map(|path| DepthSource {
            path,
            encoding: DepthEncoding::Npy { world_per_unit: depth_world_per_unit },
            kind: DepthKind::Relative,
        });
        let mask_path = cue_beside(&image_path, "mask.npy").or_else(|| mask_files.get(i).cloned());
        scene.frames.push(Frame {
            name,
            image_path: image_path.clone(),
            intrinsics,
            pose,
            split: Split::Train,
            depth,
            normal_path: cue_beside(&image_path, "normal.npy"),
            mask_path,
        });
    }
    Ok(scene)
}

/// Writes a decoded scene in the MonoSDF layout: `cameras.npz` (`world_mat_i`,
/// `scale_mat_i` from the scene's normalisation), `NNNNNN_rgb.png` and, where present,
/// `NNNNNN_depth.npy` (depth in the normalised frame), `NNNNNN_normal.npy` ((3, H, W) in
/// [0, 1]) and `NNNNNN_mask.npy`. Lens distortion cannot be stored in this format.
pub fn write(scene: &Scene, dir: &Path) -> Result<()> {
    if !scene.is_decoded() {
        return Err(DataError::invalid(dir, "the scene must be decoded before it is written"));
    }
    if scene.frames.iter().any(|f| !f.intrinsics.is_pinhole()) {
        return Err(DataError::invalid(dir, "cameras.npz cannot store lens distortion; undistort the images first"));
    }
    crate::error::create_dir(dir)?;
    let scale_mat = scene.normalization.normalized_to_world_matrix();
    let row_major = |m: &DMat4| NpyArray::f64(vec![4, 4], m.transpose().to_cols_array().to_vec());
    let mut arrays = Vec::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let k = &f.intrinsics;
        let (r, t) = f.pose.to_w2c();
        let mut w2c = DMat4::from_mat3(r);
        w2c.w_axis = t.extend(1.0);
        let k4 = DMat4::from_cols(
            glam::DVec4::new(k.fx, 0.0, 0.0, 0.0),
            glam::DVec4::new(0.0, k.fy, 0.0, 0.0),
            glam::DVec4::new(k.cx, k.cy, 1.0, 0.0),
            glam::DVec4::W,
        );
        arrays.push((format!("world_mat_{i}"), row_major(&(k4 * w2c))));
        arrays.push((format!("scale_mat_{i}"), row_major(&scale_mat)));
        let stem = format!("{i:06}");
        crate::error::write_file(&dir.join(format!("{stem}_rgb.png")), &scene.images[i].to_png())?;
        if let Some(Some(d)) = scene.depths.get(i) {
            let s = scene.normalization.scale;
            let v: Vec<f32> =
                d.data.iter().map(|&x| if x == 0 { 0.0 } else { (x as f64 * d.world_per_unit * s) as f32 }).collect();
            let a = NpyArray::f32(vec![d.height as usize, d.width as usize], v);
            crate::npy::write_npy_file(&dir.join(format!("{stem}_depth.npy")), &a)?;
        }
        if let Some(Some(nm)) = scene.normals.get(i) {
            crate::npy::write_npy_file(&dir.join(format!("{stem}_normal.npy")), &crate::image::normals_to_npy(nm))?;
        }
        if let Some(Some(m)) = scene.masks.get(i) {
            let a = NpyArray { shape: vec![m.height as usize, m.width as usize], data: NpyData::U8(m.data.clone()) };
            crate::npy::write_npy_file(&dir.join(format!("{stem}_mask.npy")), &a)?;
        }
    }
    write_npz(&dir.join("cameras.npz"), &arrays)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decomposition_recovers_k_and_pose() {
        let pose = Pose::look_at(DVec3::new(1.0, -2.0, 0.5), DVec3::new(0.2, 0.1, 0.0), DVec3::Z).unwrap();
        let (r, t) = pose.to_w2c();
        let k =
            DMat3::from_cols(DVec3::new(500.0, 0.0, 0.0), DVec3::new(0.0, 480.0, 0.0), DVec3::new(160.0, 120.0, 1.0));
        let kr = k * r;
        let kt = k * t;
        for scale in [1.0, -3.0] {
            let mut p = DMat4::from_mat3(kr * scale);
            p.w_axis = (kt * scale).extend(1.0);
            let ([fx, fy, cx, cy, s], r2, t2) = decompose_projection(&p).unwrap();
            assert!((fx - 500.0).abs() < 1e-9 && (fy - 480.0).abs() < 1e-9);
            assert!((cx - 160.0).abs() < 1e-9 && (cy - 120.0).abs() < 1e-9 && s.abs() < 1e-9);
            assert!((r2 - r).abs().to_cols_array().iter().all(|v| *v < 1e-12));
            assert!((t2 - t).length() < 1e-9);
        }
    }
}
