//! Loading a scene: detect the format, read its metadata, check it, decode the pixels in
//! parallel, derive the bounds, the normalisation and the held-out split.
//!
//! **Bounds** (the region of interest, world frame), in order of preference:
//! 1. metric depth: back-projected depth of up to 24 frames (every 4th pixel), the
//!    0.2–99.8 % range per axis, padded by 2 % of its size;
//! 2. sparse points (COLMAP): the 1–99 % range per axis, grown to hold every camera: the
//!    points' range cuts the background the cameras see, and a face of the box between a
//!    camera and its subject would receive that background as a sheet;
//! 3. the photographs: surface points a plane sweep finds in up to 64 frames
//!    ([`crate::stereo::points_from_photographs`]) and finds again from two other frames,
//!    their 1–99 % range grown by 10 %, when that box holds most cameras or the cameras'
//!    axes do not converge; for a room, grown towards what each swept camera sees out to
//!    the points' typical distance, by at most 30 % per side (plain walls and ceilings
//!    give the sweep nothing);
//! 4. cameras alone: if the optical axes converge in front of the cameras (an object
//!    capture) a cube around the least-squares convergence point whose half-size is the
//!    median camera distance times the sine of half the narrower field of view (what the
//!    cameras can all see); otherwise the camera positions' box grown by its own size
//!    (a rough guess for rooms without depth or texture, reported as such).
//!
//! The **kind** is indoor when most cameras lie inside the bounds (seen from inside) or all
//! look roughly the same way (mean viewing direction longer than 0.9: a stretch of a room
//! scan), and then the camera positions are added to the bounds (for sparse points they
//! are added whatever the kind, after it is decided). The **normalisation** maps the
//! bounds into [-1, 1]³ with a 10 % margin, unless the dataset brings its own (IDR's
//! `scale_mat`). The **held-out split** is the dataset's own test split when it has one,
//! else every `holdout_every`-th frame starting with frame 0 (the LLFF/NeRF convention).

use crate::error::{DataError, Result};
use crate::image::{load_depth, load_mask, load_normals, load_rgb};
use crate::scene::{DepthKind, Frame, LoadOptions, Scene, SceneKind, Split};
use geom::{Aabb, Normalization};
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::path::Path;

/// Loads a scene from a file or folder in any supported format.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Scene> {
    let format = crate::formats::detect(path)?;
    let mut scene = crate::formats::read(format, path)?;
    finish(&mut scene, opts)?;
    Ok(scene)
}

/// Checks a described scene and completes it: downscaled intrinsics, decoded pixels (when
/// asked), bounds, normalisation, kind, held-out split and warnings.
pub fn finish(scene: &mut Scene, opts: &LoadOptions) -> Result<()> {
    if scene.frames.is_empty() {
        return Err(DataError::invalid(&scene.source, "the scene has no frames (empty scene)"));
    }
    for f in &scene.frames {
        if !f.image_path.is_file() {
            return Err(not_an_image_file(f));
        }
    }
    check_image_sizes(scene)?;
    check_depth_files(scene, opts.decode)?;
    if opts.downscale == 0 {
        return Err(DataError::invalid(&scene.source, "the downscale factor must be at least 1 (1 = full resolution)"));
    }
    let factor = opts.downscale;
    let most = scene.frames.iter().map(|f| f.intrinsics.width.min(f.intrinsics.height)).min().unwrap_or(0);
    if let Some(f) = scene.frames.iter().find(|f| f.intrinsics.width < factor || f.intrinsics.height < factor) {
        return Err(DataError::invalid(
            &f.image_path,
            format!(
                "a downscale of {factor} leaves no whole pixel of this {}×{} image (frame {}): use at most {most}",
                f.intrinsics.width, f.intrinsics.height, f.name
            ),
        ));
    }
    for f in &mut scene.frames {
        f.intrinsics = f.intrinsics.downscaled(factor);
    }
    scene.background = opts.background;
    if opts.decode {
        decode(scene, factor)?;
        let empty: Vec<usize> = (0..scene.frames.len())
            .filter(|&i| scene.depths.get(i).and_then(|d| d.as_ref()).is_some_and(|d| d.data.iter().all(|&v| v == 0)))
            .collect();
        warn_empty_depth(scene, &empty);
    }
    if scene.normalization_source.is_empty() {
        let (bounds, kind, how) = estimate_bounds(scene, factor, !opts.decode)?;
        scene.bounds = bounds;
        scene.kind = kind;
        scene.normalization = Normalization::fit_box(&bounds, 0.1);
        scene.normalization_source = how;
    } else {
        // The dataset's own normalisation maps the region of interest into the unit sphere.
        let n = scene.normalization;
        scene.bounds = n.box_to_world(&Aabb::new(DVec3::splat(-1.0), DVec3::splat(1.0)));
        scene.kind = kind_from_cameras(scene, &scene.bounds, FORWARD_ALIKE);
        scene.kind_source = KIND_FROM_CAMERAS.into();
    }
    scene.heldout = if scene.frames.iter().any(|f| f.split == Split::Test) {
        (0..scene.frames.len()).filter(|&i| scene.frames[i].split == Split::Test).collect()
    } else if opts.holdout_every > 0 && scene.frames.len() >= 2 {
        (0..scene.frames.len()).step_by(opts.holdout_every).collect()
    } else {
        Vec::new()
    };
    if scene.heldout.len() == scene.frames.len() {
        let why = if scene.frames.iter().any(|f| f.split == Split::Test) {
            "the dataset's test split holds them all".to_string()
        } else {
            let k = opts.holdout_every;
            format!("holding out one frame in every {k} (--holdout-every {k}) takes them all")
        };
        scene
            .warnings
            .push(format!("all {} frames are held out ({why}): no frame is left to train on", scene.frames.len()));
    }
    warn_about_cameras(scene);
    Ok(())
}

/// Compares each image's header with its camera's size; warns when the sizes differ
/// between frames.
fn check_image_sizes(scene: &mut Scene) -> Result<()> {
    let sizes: Vec<Result<(u32, u32)>> =
        scene.frames.par_iter().map(|f| crate::image::image_size(&f.image_path)).collect();
    let mut distinct = std::collections::BTreeSet::new();
    for (f, s) in scene.frames.iter().zip(sizes) {
        let (w, h) = s?;
        let k = &f.intrinsics;
        if (w, h) != (k.width, k.height) {
            return Err(DataError::invalid(
                &f.image_path,
                format!("image is {w}×{h} but its camera (frame {}) says {}×{}", f.name, k.width, k.height),
            ));
        }
        distinct.insert((w, h));
    }
    if distinct.len() > 1 {
        let list: Vec<String> = distinct.iter().map(|(w, h)| format!("{w}×{h}")).collect();
        scene.warnings.push(format!("images have different sizes: {}", list.join(", ")));
    }
    Ok(())
}

/// The error for a frame whose image path is not a readable file, saying what it is: a
/// folder, a symbolic link that leads nowhere or in a loop, something else, or nothing.
fn not_an_image_file(f: &Frame) -> DataError {
    let p = &f.image_path;
    let invalid = |what: String| DataError::invalid(p, format!("the image of frame {} {what}", f.name));
    match std::fs::metadata(p) {
        Ok(m) if m.is_dir() => invalid("is a folder, not an image file".into()),
        Ok(_) => invalid("is not a regular file (a device, socket or pipe), not an image file".into()),
        Err(e) => match std::fs::symlink_metadata(p) {
            Ok(m) if m.file_type().is_symlink() => invalid(describe_broken_link(p, &e)),
            _ if e.kind() == std::io::ErrorKind::NotFound => DataError::io(
                p,
                std::io::Error::new(std::io::ErrorKind::NotFound, format!("image of frame {} not found", f.name)),
            ),
            _ => DataError::io(p, e),
        },
    }
}

/// What is wrong with a symbolic link that cannot be followed: a loop (followed link by
/// link, up to 40 of them, as the system does) or a target that does not exist.
fn describe_broken_link(link: &Path, err: &std::io::Error) -> String {
    let mut seen = std::collections::HashSet::new();
    let mut at = link.to_path_buf();
    for _ in 0..40 {
        if !seen.insert(at.clone()) {
            return "is a symbolic link in a loop (following it leads back to it), not an image file".into();
        }
        match std::fs::read_link(&at) {
            Ok(target) => at = at.parent().unwrap_or(Path::new("")).join(target),
            Err(_) if std::fs::symlink_metadata(&at).is_err() => {
                return format!("is a symbolic link to {}, which does not exist", at.display());
            }
            Err(_) => break,
        }
    }
    format!("is a symbolic link that cannot be followed: {err}")
}

/// One warning for many of a kind: the item itself when there is one, else how many, the
/// first few and how many more, so 20 000 duplicate frames are one line, not 19 999.
pub(crate) fn summarize(warnings: &mut Vec<String>, items: Vec<String>, what: &str) {
    const EXAMPLES: usize = 3;
    match items.len() {
        0 => {}
        1 => warnings.extend(items),
        n => {
            let shown = items[..n.min(EXAMPLES)].join("; ");
            let more = if n > EXAMPLES { format!("; and {} more", n - EXAMPLES) } else { String::new() };
            warnings.push(format!("{n} {what}: {shown}{more}"));
        }
    }
}

/// Reads the header of every depth file: a PNG must be single-channel 16-bit, and a depth
/// map must have its image's size. A size that differs is an error naming the file at the
/// files' sizes when the pixels are to be used (`strict`), else a warning (`inspect`);
/// such a depth map is left out of the bounds.
fn check_depth_files(scene: &mut Scene, strict: bool) -> Result<()> {
    let sizes: Vec<Option<Result<(u32, u32)>>> =
        scene.frames.par_iter().map(|f| f.depth.as_ref().map(crate::image::depth_size)).collect();
    let mut differ = Vec::new();
    for (f, size) in scene.frames.iter().zip(sizes) {
        let (Some(src), Some(size)) = (&f.depth, size) else { continue };
        let (w, h) = size?;
        let k = &f.intrinsics;
        if (w, h) != (k.width, k.height) {
            let msg = format!("depth map is {w}×{h} but the image of frame {} is {}×{}", f.name, k.width, k.height);
            if strict {
                return Err(DataError::invalid(&src.path, msg));
            }
            differ.push(format!("{}: {msg}", src.path.display()));
        }
    }
    summarize(&mut scene.warnings, differ, "depth maps differ in size from their images (left out of the bounds)");
    Ok(())
}

/// Warns about the depth maps of `frames` without a single valid pixel (every value 0).
fn warn_empty_depth(scene: &mut Scene, frames: &[usize]) {
    let items = frames
        .iter()
        .filter_map(|&i| {
            let f = &scene.frames[i];
            Some(format!(
                "depth map {} of frame {} has no valid pixel (every value is 0, missing)",
                f.depth.as_ref()?.path.display(),
                f.name
            ))
        })
        .collect();
    summarize(&mut scene.warnings, items, "depth maps have no valid pixel");
}

/// Decodes every image and cue in parallel.
fn decode(scene: &mut Scene, factor: u32) -> Result<()> {
    let background = scene.background;
    type Decoded = (
        crate::image::Image8,
        Option<crate::image::Mask>,
        Option<crate::image::DepthMap>,
        Option<crate::image::NormalMap>,
        bool,
    );
    let decoded: Vec<Result<Decoded>> = scene
        .frames
        .par_iter()
        .map(|f: &Frame| {
            let (img, alpha) = load_rgb(&f.image_path, factor, background)?;
            let had_alpha = alpha.is_some();
            let k = &f.intrinsics;
            if (img.width, img.height) != (k.width, k.height) {
                return Err(DataError::invalid(
                    &f.image_path,
                    format!("decoded image is {}×{}, expected {}×{}", img.width, img.height, k.width, k.height),
                ));
            }
            let same_size = |w: u32, h: u32, p: &Path, what: &str| {
                if (w, h) == (img.width, img.height) {
                    Ok(())
                } else {
                    Err(DataError::invalid(
                        p,
                        format!("{what} is {w}×{h} but the image of frame {} is {}×{}", f.name, img.width, img.height),
                    ))
                }
            };
            let depth = match &f.depth {
                Some(src) => {
                    let d = load_depth(src, factor)?;
                    same_size(d.width, d.height, &src.path, "depth map")?;
                    Some(d)
                }
                None => None,
            };
            let normals = match &f.normal_path {
                Some(p) => {
                    let n = load_normals(p, factor)?;
                    same_size(n.width, n.height, p, "normal map")?;
                    Some(n)
                }
                None => None,
            };
            let mask = match &f.mask_path {
                Some(p) => {
                    let m = load_mask(p, factor)?;
                    same_size(m.width, m.height, p, "mask")?;
                    Some(m)
                }
                None => alpha,
            };
            Ok((img, mask, depth, normals, had_alpha))
        })
        .collect();
    let n = scene.frames.len();
    let (mut images, mut masks, mut depths, mut normals) =
        (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    scene.images_have_alpha = false;
    for d in decoded {
        let (img, m, dep, nrm, had_alpha) = d?;
        scene.images_have_alpha |= had_alpha;
        images.push(img);
        masks.push(m);
        depths.push(dep);
        normals.push(nrm);
    }
    scene.images = images;
    scene.masks = masks;
    scene.depths = depths;
    scene.normals = normals;
    Ok(())
}

/// Per-axis `lo`–`hi` quantile box of points.
pub fn quantile_box(points: &[DVec3], lo: f64, hi: f64) -> Aabb {
    if points.is_empty() {
        return Aabb::EMPTY;
    }
    let axis = |get: fn(&DVec3) -> f64| {
        let mut v: Vec<f64> = points.iter().map(get).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        (sorted_quantile(&v, lo), sorted_quantile(&v, hi))
    };
    let (x0, x1) = axis(|p| p.x);
    let (y0, y1) = axis(|p| p.y);
    let (z0, z1) = axis(|p| p.z);
    Aabb::new(DVec3::new(x0, y0, z0), DVec3::new(x1, y1, z1))
}

/// The `q` quantile of `sorted` (ascending, not empty): the value at the nearest rank.
fn sorted_quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
}

/// World points from the metric depth of up to 24 frames, every 4th pixel, and the frames
/// among them whose depth map has no valid pixel. Depth maps of another size than their
/// image are left out.
fn depth_points(scene: &Scene, factor: u32) -> Result<(Vec<DVec3>, Vec<usize>)> {
    let with_depth: Vec<usize> = (0..scene.frames.len())
        .filter(|&i| scene.frames[i].depth.as_ref().is_some_and(|d| d.kind == DepthKind::Metric))
        .collect();
    let step = with_depth.len().div_ceil(24).max(1);
    let chosen: Vec<usize> = with_depth.into_iter().step_by(step).collect();
    let per_frame: Vec<Result<(Vec<DVec3>, bool)>> = chosen
        .par_iter()
        .map(|&i| {
            let f = &scene.frames[i];
            let owned;
            let d = match scene.depths.get(i).and_then(|d| d.as_ref()) {
                Some(d) => d,
                None => {
                    owned = load_depth(f.depth.as_ref().expect("chosen frames have depth"), factor)?;
                    &owned
                }
            };
            let k = &f.intrinsics;
            let empty = d.data.iter().all(|&v| v == 0);
            let mut pts = Vec::new();
            if (d.width, d.height) != (k.width, k.height) {
                return Ok((pts, empty));
            }
            for row in (0..d.height).step_by(4) {
                for col in (0..d.width).step_by(4) {
                    if let Some(z) = d.get(col, row) {
                        let ray = geom::pixel_center_ray(k, &f.pose, col, row);
                        pts.push(ray.at_depth(z));
                    }
                }
            }
            Ok((pts, empty))
        })
        .collect();
    let (mut all, mut empty) = (Vec::new(), Vec::new());
    for (&i, p) in chosen.iter().zip(per_frame) {
        let (pts, no_pixel) = p?;
        all.extend(pts);
        if no_pixel {
            empty.push(i);
        }
    }
    Ok((all, empty))
}

/// Least-squares point closest to every camera's optical axis, and whether it lies in front
/// of most cameras (the axes converge on an object).
pub fn axes_convergence(frames: &[Frame]) -> Option<(DVec3, bool)> {
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for f in frames {
        let d = f.pose.forward();
        let m = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * f.pose.center();
    }
    if a.determinant().abs() < 1e-9 * (frames.len() as f64).powi(3) {
        return None;
    }
    let c = a.inverse() * b;
    let in_front = frames.iter().filter(|f| f.pose.forward().dot(c - f.pose.center()) > 0.0).count();
    Some((c, in_front * 10 >= frames.len() * 9))
}

/// Cameras whose mean viewing direction is longer than this all look roughly the same way.
const FORWARD_ALIKE: f64 = 0.9;
/// The same for cameras whose surfaces were found in the photographs: a stretch of a room
/// seen from one side, however much each camera pans.
const FORWARD_ALIKE_PANNING: f64 = 0.7;

/// Indoor when most cameras are inside the bounds, or when their mean viewing direction is
/// longer than `forward_alike` (a forward-facing stretch of a room scan, as a short RGB-D
/// sequence is): an object capture looks at its subject from directions spread over a
/// wide arc.
fn kind_from_cameras(scene: &Scene, bounds: &Aabb, forward_alike: f64) -> SceneKind {
    let n = scene.frames.len();
    let mean_forward = scene.frames.iter().map(|f| f.pose.forward()).sum::<DVec3>() / n.max(1) as f64;
    if scene.most_cameras_inside(bounds) || mean_forward.length() > forward_alike {
        SceneKind::Indoor
    } else {
        SceneKind::Object
    }
}

/// The bounds, the kind and how the bounds were found; `warn_empty` adds a warning for the
/// depth maps read here that have no valid pixel (when the pixels were not decoded, these
/// are the only ones read).
fn estimate_bounds(scene: &mut Scene, factor: u32, warn_empty: bool) -> Result<(Aabb, SceneKind, String)> {
    let centers = scene.camera_centers();
    let (dp, empty) = depth_points(scene, factor)?;
    if warn_empty {
        warn_empty_depth(scene, &empty);
    }
    let mut photo_kind = None;
    let mut hold_cameras = false;
    let (mut bounds, how) = if dp.len() >= 100 {
        // Quantiles drop sensor outliers; the 2 % pad gives back the rarely seen extremes
        // (a ceiling seen in few views).
        let q = quantile_box(&dp, 0.002, 0.998);
        (Aabb::new(q.min - q.extent() * 0.02, q.max + q.extent() * 0.02), "back-projected depth".to_string())
    } else if let Some(b) = scene.declared_bounds {
        (b, "the dataset's declared box (instant-ngp aabb_scale)".to_string())
    } else if scene.points.len() >= 20 {
        hold_cameras = true;
        (quantile_box(&scene.points, 0.01, 0.99), "sparse points (1–99 %) and the cameras".to_string())
    } else if let Some((b, how, kind)) = photo_bounds(scene, &centers, factor)? {
        photo_kind = Some(kind);
        (b, how)
    } else {
        match axes_convergence(&scene.frames) {
            Some((c, true)) => {
                let mut dist: Vec<f64> = centers.iter().map(|p| (*p - c).length()).collect();
                dist.sort_by(|a, b| a.total_cmp(b));
                let median = dist[dist.len() / 2];
                let half_fov = scene
                    .frames
                    .iter()
                    .map(|f| {
                        let k = &f.intrinsics;
                        (0.5 * k.width as f64 / k.fx).atan().min((0.5 * k.height as f64 / k.fy).atan())
                    })
                    .fold(f64::INFINITY, f64::min);
                let r = median * half_fov.sin();
                (Aabb::from_center_half(c, DVec3::splat(r)), "convergence of the camera axes".to_string())
            }
            _ => {
                let b = Aabb::from_points(&centers);
                let grow = b.extent().max_element().max(1e-3);
                (b.padded(grow), "camera positions only (rough guess: no depth or points)".to_string())
            }
        }
    };
    if bounds.is_empty() || !bounds.diagonal().is_finite() || bounds.diagonal() <= 0.0 {
        return Err(DataError::invalid(&scene.source, "cannot derive scene bounds (degenerate cameras and no depth)"));
    }
    scene.kind_source = match photo_kind {
        Some(SceneKind::Indoor) => {
            "from the photographs: the surfaces they show surround the cameras or lie to one side".into()
        }
        _ => KIND_FROM_CAMERAS.into(),
    };
    // The kind is read from the surfaces' box before it grows to the cameras.
    let kind = photo_kind.unwrap_or_else(|| kind_from_cameras(scene, &bounds, FORWARD_ALIKE));
    if kind == SceneKind::Indoor || hold_cameras {
        for c in &centers {
            bounds = bounds.grow(*c);
        }
    }
    Ok((bounds, kind, how))
}

/// Points the bounds sweep must confirm before its box is taken.
const MIN_PHOTO_POINTS: usize = 200;
/// The width (pixels) about which the bounds sweep looks at the pictures.
const PHOTO_SWEEP_WIDTH: u32 = 320;
/// Other swept frames that must find a point again for it to count
/// ([`crate::stereo::PhotoPoints::agreed`]).
const PHOTO_AGREEING_FRAMES: usize = 2;
/// The share of the confirmed points within whose distance from their camera a room's
/// box holds every swept camera's view ([`photo_bounds`]).
const PHOTO_VIEW_DEPTH: f64 = 0.75;
/// The most that view grows the points' box on each side, as a share of the points'
/// range: the corners of a view reach past the floor and the walls they meet sooner.
const PHOTO_VIEW_GROWTH: f64 = 0.3;

/// The bounds from the photographs ([`crate::stereo::points_from_photographs`]): the
/// points the plane sweep finds near the cameras ([`FAR_POINT`]) and finds again from two
/// other frames ([`PHOTO_AGREEING_FRAMES`]), their 1–99 % range per axis grown by 10 % of
/// its size.
/// Taken when the box holds most cameras (a room seen from inside, whichever way they
/// look) or when their axes do not converge on something in front of them; an object
/// capture keeps the box of the convergence, which the sweep's points on the background
/// would only widen. A box that holds most cameras, or cameras that look roughly one way
/// ([`FORWARD_ALIKE_PANNING`]), make the scene indoor. `None` when the sweep confirms too
/// few points. `centers`: the camera centres.
///
/// In a room the box then grows to hold what each swept camera sees out to the distance
/// within which three in four of the confirmed points lie ([`PHOTO_VIEW_DEPTH`]), by at
/// most 30 % of the points' range on each side ([`PHOTO_VIEW_GROWTH`]): a plain
/// wall or ceiling gives the sweep nothing to match, yet it is there in the pictures, and
/// a box face in front of it would stand in for it. A loose box costs little (the prior
/// shrinks its grid to what it fills); a tight one cuts surfaces away.
fn photo_bounds(scene: &Scene, centers: &[DVec3], factor: u32) -> Result<Option<(Aabb, String, SceneKind)>> {
    let chosen = crate::stereo::bounds_frames(scene.frames.len());
    // The sweep matches 7 × 7 patches, which a pose error of half a degree shifts by a few
    // pixels at 640 wide and less than two at 320: it looks at the pictures about
    // PHOTO_SWEEP_WIDTH wide.
    let narrowest = chosen.iter().map(|&i| scene.frames[i].intrinsics.width).min().unwrap_or(0);
    let extra = (narrowest / PHOTO_SWEEP_WIDTH).max(1);
    let images: Vec<Result<(usize, crate::image::Image8)>> = chosen
        .par_iter()
        .map(|&i| match scene.images.get(i) {
            Some(img) if extra == 1 => Ok((i, img.clone())),
            _ => load_rgb(&scene.frames[i].image_path, factor * extra, scene.background).map(|(img, _)| (i, img)),
        })
        .collect();
    let images = images.into_iter().collect::<Result<Vec<_>>>()?;
    let cameras: Vec<(geom::Intrinsics, geom::Pose)> =
        scene.frames.iter().map(|f| (f.intrinsics.downscaled(extra), f.pose)).collect();
    let mut found = crate::stereo::points_from_photographs(&cameras, &images);
    let swept = found.points.len();
    if swept < MIN_PHOTO_POINTS {
        return Ok(None);
    }
    // False matches that survive the sweep's checks lie far beyond the rest: drop points
    // farther from every camera than FAR_POINT times the median such distance.
    let nearest: Vec<f64> = found
        .points
        .iter()
        .map(|p| centers.iter().map(|c| (*p - *c).length_squared()).fold(f64::INFINITY, f64::min).sqrt())
        .collect();
    let mut sorted = nearest.clone();
    sorted.sort_by(f64::total_cmp);
    let limit = FAR_POINT * sorted[sorted.len() / 2];
    let (points, found_by) =
        found.points.iter().zip(&found.found_by).zip(&nearest).filter(|(_, &d)| d <= limit).map(|(pf, _)| pf).unzip();
    found.points = points;
    found.found_by = found_by;
    let swept_centres: Vec<DVec3> = images.iter().map(|(i, _)| scene.frames[*i].pose.center()).collect();
    let agreed = found.agreed(&swept_centres, PHOTO_AGREEING_FRAMES);
    if agreed.len() < MIN_PHOTO_POINTS {
        return Ok(None);
    }
    let points: Vec<DVec3> = agreed.iter().map(|(p, _)| *p).collect();
    let q = quantile_box(&points, 0.01, 0.99);
    let mut b = Aabb::new(q.min - q.extent() * 0.1, q.max + q.extent() * 0.1);
    let kind = kind_from_cameras(scene, &b, FORWARD_ALIKE_PANNING);
    if kind == SceneKind::Object && matches!(axes_convergence(&scene.frames), Some((_, true))) {
        return Ok(None);
    }
    let mut view = String::new();
    if kind == SceneKind::Indoor {
        let mut depths: Vec<f64> = agreed.iter().map(|(_, d)| *d).collect();
        depths.sort_by(f64::total_cmp);
        let reach = sorted_quantile(&depths, PHOTO_VIEW_DEPTH);
        let mut seen = Aabb::EMPTY;
        for (i, _) in &images {
            let (k, pose) = (&cameras[*i].0, &cameras[*i].1);
            for (col, row) in [(0, 0), (k.width - 1, 0), (0, k.height - 1), (k.width - 1, k.height - 1)] {
                seen = seen.grow(geom::pixel_center_ray(k, pose, col, row).at(reach));
            }
        }
        let most = q.extent() * PHOTO_VIEW_GROWTH;
        b = Aabb::new(b.min.min(seen.min.max(b.min - most)), b.max.max(seen.max.min(b.max + most)));
        view = format!(", grown towards what each swept camera sees within {reach:.3}, where 3 in 4 of the points lie");
    }
    let how = format!(
        "the photographs: a plane sweep of {} frames found {swept} surface points, {} of them found again from two other frames (1–99 %{view})",
        found.frames,
        agreed.len()
    );
    Ok(Some((b, how, kind)))
}

/// How the kind is decided when the photographs do not decide it.
const KIND_FROM_CAMERAS: &str = "from where the cameras are";
/// Sweep points farther from every camera than this many times the median distance are
/// false matches.
const FAR_POINT: f64 = 3.0;

/// Warns about cameras far from the others and about duplicate frames.
fn warn_about_cameras(scene: &mut Scene) {
    let centers = scene.camera_centers();
    if centers.len() >= 4 {
        let median = |mut v: Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let mid = DVec3::new(
            median(centers.iter().map(|c| c.x).collect()),
            median(centers.iter().map(|c| c.y).collect()),
            median(centers.iter().map(|c| c.z).collect()),
        );
        let dist: Vec<f64> = centers.iter().map(|c| (*c - mid).length()).collect();
        let typical = median(dist.clone()).max(1e-9);
        let far = scene
            .frames
            .iter()
            .zip(&dist)
            .filter(|(_, d)| **d > 5.0 * typical)
            .map(|(f, d)| {
                format!(
                    "camera of frame {} is far outside the others ({:.3} from their median centre, typical {:.3})",
                    f.name, d, typical
                )
            })
            .collect();
        summarize(&mut scene.warnings, far, "cameras are far outside the others");
    }
    let mut seen_paths = std::collections::HashMap::new();
    let mut dupes = Vec::new();
    for (i, f) in scene.frames.iter().enumerate() {
        if let Some(j) = seen_paths.insert(f.image_path.clone(), i) {
            dupes.push(format!(
                "frames {} and {} use the same image {}",
                scene.frames[j].name,
                f.name,
                f.image_path.display()
            ));
        }
    }
    for i in 1..scene.frames.len() {
        let (a, b) = (&scene.frames[i - 1], &scene.frames[i]);
        if a.image_path != b.image_path
            && (a.pose.center() - b.pose.center()).length() < 1e-9
            && (a.pose.rotation - b.pose.rotation).abs().to_cols_array().iter().all(|v| *v < 1e-9)
        {
            dupes.push(format!("frames {} and {} have identical poses", a.name, b.name));
        }
    }
    summarize(&mut scene.warnings, dupes, "frames repeat another (the same image or an identical pose)");
}
