//! 7-Scenes style RGB-D frames: `frame-NNNNNN.color.{png,jpg}`, `frame-NNNNNN.depth.png`
//! (16-bit millimetres, 0 = invalid) and `frame-NNNNNN.pose.txt` (4×4 camera-to-world,
//! OpenCV axes), with one `camera-intrinsics.txt` (3×3 K, row-major).
//!
//! Frames are read from the given folder, else from its `rgbd-frames/` subfolder (the
//! 3DMatch packaging), else from all its `seq-XX/` folders in order (the original 7-Scenes
//! layout). `camera-intrinsics.txt` is looked for in the given folder, then its parent.
//!
//! The original 7-Scenes depth comes from the Kinect's depth camera and is not registered
//! to the colour images; it is used as given, aligned pixel for pixel.
//!
//! ```no_run
//! let scene = data::formats::rgbd_frames::read(std::path::Path::new("7scenes/chess"))?;
//! println!("{} frames", scene.frames.len());
//! # Ok::<(), data::DataError>(())
//! ```

use super::writing::{check_decoded, depths_in_mm, mat4_text, mm_png_depth, name_list, single_camera};
use super::{check_camera_matrix, natural_key, parse_mat4_rows, pose_from_c2w, read_numbers};
use crate::error::{self, DataError, Result};
use crate::image::depth_to_png;
use crate::scene::{Format, Frame, Scene};
use geom::{Convention, Intrinsics};
use std::path::{Path, PathBuf};

const INTRINSICS_FILE: &str = "camera-intrinsics.txt";
const POSE_SUFFIX: &str = ".pose.txt";

/// True for a folder with `frame-N.pose.txt` files in it, in `rgbd-frames/` or in `seq-XX/`
/// folders. `camera-intrinsics.txt` is not required here, so that a missing one is reported
/// by [`read`] rather than as an unknown format.
pub fn detect(path: &Path) -> bool {
    path.is_dir() && !frame_dirs(path).0.is_empty()
}

/// Reads the described scene: every frame with a pose file, sorted naturally within each
/// folder, folders in order.
pub fn read(path: &Path) -> Result<Scene> {
    let (dirs, in_sequences) = frame_dirs(path);
    if dirs.is_empty() {
        return Err(DataError::invalid(path, "no frame-N.pose.txt files here, in rgbd-frames/ or in seq-XX/ folders"));
    }
    let mut scene = Scene::empty(Format::RgbdFrames, path.to_path_buf(), Convention::OpenCv);
    let k_file = find_intrinsics(path)?;
    let k_matrix = read_k(&k_file, &mut scene.warnings)?;

    // Frame names carry the sequence when there are sequences, since numbers restart in each.
    let mut without_depth = Vec::new();
    let mut without_pose = Vec::new();
    let mut intrinsics: Option<Intrinsics> = None;
    for dir in &dirs {
        let stems = frame_stems(dir)?;
        for p in super::list_dir(dir)? {
            let Some(file) = p.file_name().and_then(|n| n.to_str()) else { continue };
            let colour = file.strip_suffix(".color.png").or_else(|| file.strip_suffix(".color.jpg"));
            if colour.is_some_and(|s| s.starts_with("frame-") && !stems.iter().any(|t| t == s)) {
                without_pose.push(p.display().to_string());
            }
        }
        for stem in stems {
            let name = match (in_sequences, dir.file_name()) {
                (true, Some(seq)) => format!("{}_{stem}", seq.to_string_lossy()),
                _ => stem.clone(),
            };
            let image_path = color_path(dir, &stem);
            let k = match intrinsics {
                Some(k) => k,
                None => {
                    let (width, height) = crate::image::image_size(&image_path)?;
                    let [[fx, _, cx], [_, fy, cy], _] = k_matrix;
                    let k = Intrinsics::pinhole(fx, fy, cx, cy, width, height);
                    super::check_intrinsics(&k, &k_file, &name)?;
                    *intrinsics.insert(k)
                }
            };
            let pose_file = dir.join(format!("{stem}{POSE_SUFFIX}"));
            let pose = read_pose(&pose_file, &name)?;
            let depth_path = dir.join(format!("{stem}.depth.png"));
            let depth = if depth_path.is_file() {
                Some(mm_png_depth(depth_path))
            } else {
                without_depth.push(name.clone());
                None
            };
            scene.frames.push(Frame::train(name, image_path, k, pose, depth));
        }
    }
    if !without_pose.is_empty() {
        without_pose.sort();
        scene.warnings.push(format!(
            "{} colour images have no pose file (frame-N.pose.txt) and are left out: {}",
            without_pose.len(),
            name_list(&without_pose)
        ));
    }
    if !without_depth.is_empty() && without_depth.len() < scene.frames.len() {
        scene.warnings.push(format!(
            "{} of {} frames have no depth file (frame-N.depth.png): {}",
            without_depth.len(),
            scene.frames.len(),
            name_list(&without_depth)
        ));
    }
    Ok(scene)
}

/// Writes a decoded scene as `dir/camera-intrinsics.txt` and `dir/rgbd-frames/`. All frames
/// must share one undistorted camera. Frame names of the form `frame-N` are kept; otherwise
/// frames are numbered in order.
pub fn write(scene: &Scene, dir: &Path) -> Result<()> {
    check_decoded(scene, dir, "RGB-D frames")?;
    let k = single_camera(scene, dir, "RGB-D frames")?;
    let depths = depths_in_mm(scene, dir)?;
    let keep_names = {
        let mut seen = std::collections::HashSet::new();
        scene.frames.iter().all(|f| is_frame_name(&f.name) && seen.insert(f.name.as_str()))
    };
    let frames_dir = dir.join("rgbd-frames");
    error::create_dir(&frames_dir)?;
    for (i, f) in scene.frames.iter().enumerate() {
        let stem = if keep_names { f.name.clone() } else { format!("frame-{i:06}") };
        error::write_file(&frames_dir.join(format!("{stem}.color.png")), &scene.images[i].to_png())?;
        if let Some(mm) = &depths[i] {
            error::write_file(&frames_dir.join(format!("{stem}.depth.png")), &depth_to_png(k.width, k.height, mm))?;
        }
        error::write_file(
            &frames_dir.join(format!("{stem}{POSE_SUFFIX}")),
            mat4_text(f.pose.to_c2w(Convention::OpenCv)).as_bytes(),
        )?;
    }
    let k_text = format!("{} 0 {}\n0 {} {}\n0 0 1\n", k.fx, k.cx, k.fy, k.cy);
    error::write_file(&dir.join(INTRINSICS_FILE), k_text.as_bytes())
}

/// `frame-` followed by digits.
fn is_frame_name(name: &str) -> bool {
    name.strip_prefix("frame-").is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

fn has_frames(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut entries| {
        entries.any(|e| {
            e.ok().is_some_and(|e| {
                e.file_name().to_str().is_some_and(|n| n.starts_with("frame-") && n.ends_with(POSE_SUFFIX))
            })
        })
    })
}

/// The folders holding frames, in reading order, and whether they are `seq-XX` folders.
fn frame_dirs(path: &Path) -> (Vec<PathBuf>, bool) {
    if has_frames(path) {
        return (vec![path.to_path_buf()], false);
    }
    let packaged = path.join("rgbd-frames");
    if has_frames(&packaged) {
        return (vec![packaged], false);
    }
    let Ok(entries) = std::fs::read_dir(path) else {
        return (Vec::new(), false);
    };
    let mut seqs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("seq")) && has_frames(p))
        .collect();
    seqs.sort_by_cached_key(|p| {
        natural_key(&p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
    });
    (seqs, true)
}

/// Stems (`frame-000150`) of the frames of one folder, sorted naturally.
fn frame_stems(dir: &Path) -> Result<Vec<String>> {
    let mut stems: Vec<String> = super::list_dir(dir)?
        .iter()
        .filter_map(|p| p.file_name()?.to_str()?.strip_suffix(POSE_SUFFIX).map(str::to_string))
        .filter(|s| s.starts_with("frame-"))
        .collect();
    stems.sort_by_cached_key(|s| natural_key(s));
    Ok(stems)
}

/// The colour image of a frame: PNG, else JPEG; the PNG path when neither exists, so the
/// loader's error names it.
fn color_path(dir: &Path, stem: &str) -> PathBuf {
    let png = dir.join(format!("{stem}.color.png"));
    if png.is_file() {
        return png;
    }
    let jpg = dir.join(format!("{stem}.color.jpg"));
    if jpg.is_file() {
        return jpg;
    }
    png
}

fn find_intrinsics(path: &Path) -> Result<PathBuf> {
    let here = path.join(INTRINSICS_FILE);
    if here.is_file() {
        return Ok(here);
    }
    let parent = path.parent().map(|p| p.join(INTRINSICS_FILE));
    if let Some(p) = parent.as_ref().filter(|p| p.is_file()) {
        return Ok(p.clone());
    }
    let also = parent.map(|p| format!(" (nor {})", p.display())).unwrap_or_default();
    Err(DataError::invalid(
        &here,
        format!(
            "not found{also}; RGB-D frames need the 3×3 camera matrix K, row-major, in {INTRINSICS_FILE} \
             (for the original 7-Scenes Kinect data: 585 0 320 / 0 585 240 / 0 0 1)"
        ),
    ))
}

/// Reads K (3×3, row-major).
fn read_k(path: &Path, warnings: &mut Vec<String>) -> Result<[[f64; 3]; 3]> {
    let v = read_numbers(path)?;
    if v.len() != 9 {
        return Err(DataError::invalid(
            path,
            format!("expected the 9 numbers of a 3×3 camera matrix, found {}", v.len()),
        ));
    }
    check_camera_matrix([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]], path, warnings)
}

fn read_pose(path: &Path, frame: &str) -> Result<geom::Pose> {
    let m = parse_mat4_rows(&read_numbers(path)?, path, "camera-to-world pose")?;
    pose_from_c2w(m, Convention::OpenCv, path, frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::fixtures::*;
    use crate::image::DepthMap;
    use crate::scene::{DepthEncoding, DepthKind};

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("frame-{:06}", i * 3 + 7)).collect()
    }

    fn write_scene(dir: &Path, n: usize) -> Scene {
        let names = names(n);
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let scene = decoded_scene(Format::RgbdFrames, &names, Intrinsics::pinhole(28.0, 29.5, 15.5, 12.25, W, H), true);
        write(&scene, dir).expect("write");
        scene
    }

    #[test]
    fn round_trip() {
        let tmp = tempfile::tempdir().unwrap();
        let scene = write_scene(tmp.path(), 4);
        assert!(detect(tmp.path()));
        assert!(!super::super::colmap::detect(tmp.path()));
        assert!(!super::super::neural_rgbd::detect(tmp.path()));
        let back = read(tmp.path()).expect("read");
        assert_eq!(back.format, Format::RgbdFrames);
        assert_eq!(back.source_convention, Convention::OpenCv);
        assert_same_cameras(&scene, &back);
        assert_same_pixels(&scene, &back);
        let frames_dir = tmp.path().join("rgbd-frames");
        for f in &back.frames {
            assert_eq!(f.image_path, frames_dir.join(format!("{}.color.png", f.name)));
            let depth = f.depth.as_ref().expect("depth");
            assert_eq!(depth.path, frames_dir.join(format!("{}.depth.png", f.name)));
            assert_eq!(depth.encoding, DepthEncoding::Png16 { world_per_unit: 0.001 });
            assert_eq!(depth.kind, DepthKind::Metric);
        }
        // Reading the frames folder itself finds the intrinsics in its parent.
        let again = read(&frames_dir).expect("read frames folder");
        assert_same_cameras(&scene, &again);
    }

    #[test]
    fn sequences_are_read_in_order() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(&tmp.path().join("a"), 2);
        write_scene(&tmp.path().join("b"), 3);
        let root = tmp.path().join("scene");
        std::fs::create_dir(&root).unwrap();
        for (src, seq) in [("b", "seq-10"), ("a", "seq-2")] {
            std::fs::rename(tmp.path().join(src).join("rgbd-frames"), root.join(seq)).unwrap();
        }
        std::fs::copy(tmp.path().join("a").join(INTRINSICS_FILE), root.join(INTRINSICS_FILE)).unwrap();
        assert!(detect(&root));
        let scene = read(&root).expect("read sequences");
        let got: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            got,
            [
                "seq-2_frame-000007",
                "seq-2_frame-000010",
                "seq-10_frame-000007",
                "seq-10_frame-000010",
                "seq-10_frame-000013"
            ]
        );
        // A sequence folder on its own: intrinsics from the scene folder above it.
        assert_eq!(read(&root.join("seq-10")).expect("read one sequence").frames.len(), 3);
    }

    #[test]
    fn nan_pose_names_the_frame_file() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(tmp.path(), 3);
        let bad = tmp.path().join("rgbd-frames").join("frame-000010.pose.txt");
        std::fs::write(&bad, "1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
        let err = read(tmp.path()).expect_err("NaN pose must fail").to_string();
        assert!(err.contains("frame-000010.pose.txt") && err.contains("non-finite"), "{err}");
    }

    #[test]
    fn colour_image_without_pose_is_reported() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(tmp.path(), 3);
        std::fs::remove_file(tmp.path().join("rgbd-frames").join("frame-000010.pose.txt")).unwrap();
        let scene = read(tmp.path()).expect("the other frames load");
        assert_eq!(scene.frames.len(), 2);
        let w = scene.warnings.join("\n");
        assert!(w.contains("no pose file") && w.contains("frame-000010.color"), "{w}");
    }

    #[test]
    fn missing_intrinsics_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(tmp.path(), 2);
        std::fs::remove_file(tmp.path().join(INTRINSICS_FILE)).unwrap();
        assert!(detect(tmp.path()), "frames are still recognised");
        let err = read(tmp.path()).expect_err("missing intrinsics must fail").to_string();
        assert!(err.contains("camera-intrinsics.txt") && err.contains("not found"), "{err}");
    }

    #[test]
    fn bad_intrinsics_and_pose_files() {
        let tmp = tempfile::tempdir().unwrap();
        write_scene(tmp.path(), 2);
        std::fs::write(tmp.path().join(INTRINSICS_FILE), "585 0 320\n0 585 240\n").unwrap();
        let err = read(tmp.path()).expect_err("short K").to_string();
        assert!(err.contains("camera-intrinsics.txt") && err.contains("found 6"), "{err}");
        // The 640 × 480 camera of 7-Scenes does not fit these 32 × 24 images.
        std::fs::write(tmp.path().join(INTRINSICS_FILE), "585 0 320\n0 585 240\n0 0 1\n").unwrap();
        let err = read(tmp.path()).expect_err("principal point outside").to_string();
        assert!(err.contains("camera-intrinsics.txt") && err.contains("outside the 32×24 image"), "{err}");
        std::fs::write(tmp.path().join(INTRINSICS_FILE), "29 0 16\n0 29 12\n0 0 1\n").unwrap();
        let pose = tmp.path().join("rgbd-frames").join("frame-000007.pose.txt");
        std::fs::write(&pose, "1 0 0 0\n0 1 0 0\n0 0 1 x\n0 0 0 1\n").unwrap();
        let err = read(tmp.path()).expect_err("bad number").to_string();
        assert!(err.contains("frame-000007.pose.txt") && err.contains("line 3"), "{err}");
    }

    #[test]
    fn writer_refuses_what_the_format_cannot_hold() {
        let tmp = tempfile::tempdir().unwrap();
        let mut k = Intrinsics::pinhole(28.0, 28.0, 16.0, 12.0, W, H);
        k.distortion.k1 = 0.1;
        let scene = decoded_scene(Format::RgbdFrames, &["frame-0"], k, false);
        let err = write(&scene, tmp.path()).expect_err("distortion").to_string();
        assert!(err.contains("distortion"), "{err}");
        let mut scene =
            decoded_scene(Format::RgbdFrames, &["frame-0"], Intrinsics::pinhole(28.0, 28.0, 16.0, 12.0, W, H), false);
        scene.depths[0] = Some(DepthMap::from_f32(W, H, &vec![80.0; (W * H) as usize], DepthKind::Metric));
        let err = write(&scene, tmp.path()).expect_err("too deep").to_string();
        assert!(err.contains("frame-0") && err.contains("16-bit"), "{err}");
        assert!(!tmp.path().join("rgbd-frames").exists(), "nothing written on error");
    }

    #[test]
    fn real_7scenes_frames() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/7scenes-50");
        if !root.is_dir() {
            println!("skipping: ../shared/data/7scenes-50 not found");
            return;
        }
        assert!(detect(&root));
        let scene = read(&root).expect("read 7-Scenes");
        assert_eq!(scene.frames.len(), 50);
        assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
        assert_eq!(scene.frames[0].name, "frame-000150");
        for f in &scene.frames {
            let k = &f.intrinsics;
            assert_eq!(
                (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
                (585.0, 585.0, 320.0, 240.0, 640, 480),
                "{}",
                f.name
            );
            assert!(f.image_path.is_file(), "{}", f.image_path.display());
            let depth = f.depth.as_ref().expect("depth present");
            assert!(depth.path.is_file());
            assert!((f.pose.rotation.determinant() - 1.0).abs() < 1e-9);
        }
        // Indoor depth in metres: a room, not kilometres or millimetres.
        let d = crate::image::load_depth(scene.frames[0].depth.as_ref().expect("depth"), 1).expect("decode depth");
        let valid: Vec<f64> = (0..d.height)
            .flat_map(|r| (0..d.width).map(move |c| (c, r)))
            .filter_map(|(c, r)| d.get(c, r))
            .filter(|&z| z < 65.0)
            .collect();
        assert!(valid.len() > 1000);
        let mean = valid.iter().sum::<f64>() / valid.len() as f64;
        assert!((0.3..10.0).contains(&mean), "mean depth {mean} m");
    }
}
