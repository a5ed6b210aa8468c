//! `prepare`: from a folder of photographs or a video to a posed dataset the loaders read.
//!
//! The poses come from COLMAP's command-line tools (structure from motion on the CPU),
//! frames from ffmpeg. Stages, each skipped when its marker exists in `OUT/work/`, so that
//! the same command resumes a killed run:
//! 1. **frames**: a photo folder's images are listed (blurred ones are reported); a video's
//!    frames are extracted at three times the requested rate and the sharpest of each
//!    three kept (variance of the Laplacian), at most `max_frames` in all;
//! 2. **features**: SIFT, one shared OPENCV camera when all images have one size;
//! 3. **matching**: neighbours in time for a video or a long photo list, every pair for a
//!    short photo list;
//! 4. **mapping**: the incremental mapper; the model with the most images is kept;
//! 5. **undistortion**: pinhole images and model, written as `OUT/images/` and
//!    `OUT/sparse/0/` (COLMAP's layout, with the sparse points kept for the bounds).
//!
//! `OUT/prepare.json`, written last, says how many images were posed. COLMAP's frame is
//! its own: the up axis is arbitrary and the scale is not metric (photos and video carry
//! no gravity or scale), which the loaders handle, since they normalise every scene to its
//! cameras and points.

use anyhow::{bail, ensure, Context, Result};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Photo lists up to this long are matched pair by pair; longer ones (and videos) by
/// neighbours in capture order, since exhaustive matching grows with the square.
pub const EXHAUSTIVE_MAX_IMAGES: usize = 150;
/// Neighbours each image is matched with in sequential matching.
const SEQUENTIAL_OVERLAP: usize = 12;
/// Images are read by SIFT at most this size (long side), and keep at most this many
/// features: enough for indoor and object captures, and matching on two cores stays within
/// minutes for a hundred images.
const SIFT_MAX_IMAGE_SIZE: u32 = 1600;
const SIFT_MAX_FEATURES: u32 = 4096;
/// A photo whose sharpness is below this share of the set's median is reported as blurred.
const BLURRED_SHARE: f64 = 0.3;
/// Video frames are extracted at this many times the requested rate, and the sharpest of
/// each group of this many consecutive frames is kept.
const VIDEO_OVERSAMPLING: usize = 3;
/// Below this share of the images posed, the result is refused.
const MIN_REGISTERED_SHARE: f64 = 0.5;
const IMAGE_EXTENSIONS: [&str; 4] = ["jpg", "jpeg", "png", "bmp"];

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matcher {
    Exhaustive,
    Sequential,
}

impl Matcher {
    pub fn name(self) -> &'static str {
        match self {
            Matcher::Exhaustive => "exhaustive",
            Matcher::Sequential => "sequential",
        }
    }
}

#[derive(Clone, Debug)]
pub struct PrepareOptions {
    /// The COLMAP executable.
    pub colmap: PathBuf,
    /// The ffmpeg executable (ffprobe is looked for beside it).
    pub ffmpeg: PathBuf,
    /// Frames per second of video kept.
    pub fps: f64,
    /// At most this many frames are kept from a video (evenly over its length).
    pub max_frames: usize,
    /// How image pairs are chosen; `None` decides from the input (see [`EXHAUSTIVE_MAX_IMAGES`]).
    pub matcher: Option<Matcher>,
    /// No progress on stderr (tests).
    pub quiet: bool,
    /// A COLMAP stage that prints nothing for this long is stopped and run once more; a
    /// second silence is an error. COLMAP reports every image it reads, matches or
    /// registers, and every bundle adjustment, so minutes of silence mean it hangs.
    pub stall: std::time::Duration,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            colmap: "colmap".into(),
            ffmpeg: "ffmpeg".into(),
            fps: 2.0,
            max_frames: 300,
            matcher: None,
            quiet: false,
            stall: std::time::Duration::from_secs(15 * 60),
        }
    }
}

/// What `prepare` made: `OUT/prepare.json`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Prepared {
    pub input: PathBuf,
    pub video: bool,
    /// Frames per second at which a video's frames were extracted: frame `NNNNNN.jpg` is
    /// the video at (NNNNNN − 1) / rate seconds.
    #[serde(default)]
    pub video_rate: Option<f64>,
    /// Images given to COLMAP.
    pub images: usize,
    /// Images COLMAP posed (in the kept model).
    pub registered: usize,
    pub sparse_points: usize,
    pub matcher: Matcher,
    /// Seconds per stage, in order.
    pub stages: Vec<(String, f64)>,
    pub up_axis: String,
    pub scale: String,
}

/// The input, decided before any work.
enum Input {
    Photos { dir: PathBuf, names: Vec<String> },
    Video(PathBuf),
}

const STAGES: [&str; 5] = ["frames", "features", "matching", "mapping", "undistortion"];

/// Poses the photographs or video at `input` with COLMAP and writes a dataset to `out`
/// (see the module documentation). A finished `out` is returned as it is; an unfinished
/// one (with `work/`) is resumed.
pub fn prepare(input: &Path, out: &Path, opts: &PrepareOptions) -> Result<Prepared> {
    let done = out.join("prepare.json");
    if done.is_file() {
        let text = std::fs::read_to_string(&done).with_context(|| format!("reading {}", done.display()))?;
        return serde_json::from_str(&text).with_context(|| format!("{}: not a prepare summary", done.display()));
    }
    let input_kind = check_input(input, opts)?;
    check_tools(&input_kind, opts)?;
    check_output(out)?;
    let work = out.join("work");
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let marker = |stage: &str| work.join(format!("{stage}.done"));
    let mut stages = Vec::new();
    let mut run_stage = |stage: &str, f: &mut dyn FnMut() -> Result<()>| -> Result<()> {
        let t = std::time::Instant::now();
        if marker(stage).is_file() {
            stages.push((stage.to_string(), read_seconds(&marker(stage))));
            return Ok(());
        }
        // A stage run again invalidates every later one.
        for later in STAGES.iter().skip_while(|s| **s != stage) {
            let _ = std::fs::remove_file(marker(later));
        }
        if !opts.quiet {
            eprintln!("prepare: {stage}");
        }
        // Each stage starts from nothing it wrote itself, so a stalled one can simply run again.
        if let Err(e) = f() {
            match e.downcast_ref::<Stalled>() {
                Some(stalled) => {
                    eprintln!("prepare: {stalled}; running it once more");
                    f()?;
                }
                None => return Err(e),
            }
        }
        let secs = t.elapsed().as_secs_f64();
        geom::write_atomic(&marker(stage), format!("{secs:.1}\n").as_bytes())
            .with_context(|| format!("writing {}", marker(stage).display()))?;
        stages.push((stage.to_string(), secs));
        Ok(())
    };

    let list = work.join("images.txt");
    let rate_file = work.join("frame_rate.txt");
    let (image_dir, video) = match &input_kind {
        Input::Photos { dir, .. } => (dir.clone(), false),
        Input::Video(_) => (work.join("frames"), true),
    };
    run_stage("frames", &mut || {
        let names = match &input_kind {
            Input::Photos { dir, names } => {
                report_blurred(dir, names, opts.quiet)?;
                names.clone()
            }
            Input::Video(path) => {
                let names = extract_video_frames(path, &image_dir, opts)?;
                let rate = opts.fps * VIDEO_OVERSAMPLING as f64;
                geom::write_atomic(&rate_file, format!("{rate}\n").as_bytes())
                    .with_context(|| format!("writing {}", rate_file.display()))?;
                names
            }
        };
        geom::write_atomic(&list, (names.join("\n") + "\n").as_bytes())
            .with_context(|| format!("writing {}", list.display()))
    })?;
    let names: Vec<String> = std::fs::read_to_string(&list)
        .with_context(|| format!("reading {}", list.display()))?
        .lines()
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect();
    let matcher = opts.matcher.unwrap_or(if video || names.len() > EXHAUSTIVE_MAX_IMAGES {
        Matcher::Sequential
    } else {
        Matcher::Exhaustive
    });
    let colmap = Colmap { exe: &opts.colmap, work: &work, quiet: opts.quiet, images: names.len(), stall: opts.stall };
    let database = work.join("database.db");

    run_stage("features", &mut || {
        let single = video || one_image_size(&image_dir, &names)?;
        colmap.extract_features(&database, &image_dir, &list, single)
    })?;
    run_stage("matching", &mut || colmap.match_features(&database, matcher))?;
    let sparse = work.join("sparse");
    run_stage("mapping", &mut || colmap.map(&database, &image_dir, &sparse))?;
    let (model, registered) = largest_model(&sparse)?;
    check_registered(registered, names.len(), matcher)?;
    let undistorted = work.join("undistorted");
    run_stage("undistortion", &mut || colmap.undistort(&image_dir, &model, &undistorted, out))?;

    // The result must read as a dataset before it is declared done.
    let scene = data::formats::colmap::read(out)
        .with_context(|| format!("{}: the prepared model does not load", out.display()))?;
    let prepared = Prepared {
        input: input.to_path_buf(),
        video,
        video_rate: video.then(|| read_seconds(&rate_file)),
        images: names.len(),
        registered: scene.frames.len(),
        sparse_points: scene.points.len(),
        matcher,
        stages,
        up_axis: "arbitrary (COLMAP's frame: the photographs carry no gravity)".into(),
        scale: "arbitrary (not metric: the photographs carry no scale)".into(),
    };
    let json = serde_json::to_string_pretty(&prepared)?;
    geom::write_atomic(&done, json.as_bytes()).with_context(|| format!("writing {}", done.display()))?;
    if registered < names.len() && !opts.quiet {
        eprintln!(
            "prepare: {} of {} images could not be posed and are left out; more overlap between neighbouring views helps",
            names.len() - registered,
            names.len()
        );
    }
    Ok(prepared)
}

/// The number in a marker file (seconds of a stage, or the video's frame rate).
fn read_seconds(marker: &Path) -> f64 {
    std::fs::read_to_string(marker).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0.0)
}

fn check_input(input: &Path, opts: &PrepareOptions) -> Result<Input> {
    ensure!(opts.fps.is_finite() && opts.fps > 0.0, "--fps {}: frames per second must be positive", opts.fps);
    ensure!(opts.max_frames >= 3, "--max-frames {}: at least 3 frames are needed to pose a scene", opts.max_frames);
    let meta = std::fs::metadata(input).with_context(|| format!("{}: cannot read the input", input.display()))?;
    if meta.is_file() {
        return Ok(Input::Video(input.to_path_buf()));
    }
    // A folder of images, or a dataset-like folder with an images/ subfolder.
    let dir = if list_images(input)?.is_empty() && input.join("images").is_dir() {
        input.join("images")
    } else {
        input.to_path_buf()
    };
    let names = list_images(&dir)?;
    ensure!(
        names.len() >= 3,
        "{}: {} image(s) found (.jpg, .jpeg, .png, .bmp); structure from motion needs at least 3 overlapping photographs",
        dir.display(),
        names.len()
    );
    for name in &names {
        let path = dir.join(name);
        image::image_dimensions(&path).with_context(|| format!("{}: not a readable image", path.display()))?;
    }
    Ok(Input::Photos { dir, names })
}

/// Image file names in `dir` (not its subfolders), in natural order.
fn list_images(dir: &Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list the folder", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| {
            let ext = Path::new(n).extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            IMAGE_EXTENSIONS.contains(&ext.as_str()) && !n.starts_with('.')
        })
        .collect();
    names.sort_by_key(|n| data::formats::natural_key(n));
    Ok(names)
}

fn check_tools(input: &Input, opts: &PrepareOptions) -> Result<()> {
    check_tool(
        &opts.colmap,
        &["help"],
        "COLMAP",
        "apt-get install colmap (Debian, Ubuntu), or pass its path with --colmap",
    )?;
    if matches!(input, Input::Video(_)) {
        let hint = "apt-get install ffmpeg (Debian, Ubuntu), or pass its path with --ffmpeg";
        check_tool(&opts.ffmpeg, &["-version"], "ffmpeg", hint)?;
        check_tool(&ffprobe(opts), &["-version"], "ffprobe", hint)?;
    }
    Ok(())
}

fn check_tool(exe: &Path, args: &[&str], name: &str, install: &str) -> Result<()> {
    match Command::new(exe)
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("{name} is not installed (`{}` was not found): {install}", exe.display())
        }
        Err(e) => bail!("{name} (`{}`) cannot be run: {e}", exe.display()),
    }
}

fn ffprobe(opts: &PrepareOptions) -> PathBuf {
    let name = opts.ffmpeg.file_name().and_then(|n| n.to_str()).unwrap_or("ffmpeg").replacen("ffmpeg", "ffprobe", 1);
    opts.ffmpeg.with_file_name(name)
}

/// `out` must be new, empty, or an unfinished prepare folder (which is resumed).
fn check_output(out: &Path) -> Result<()> {
    if !out.exists() {
        return std::fs::create_dir_all(out)
            .with_context(|| format!("{}: cannot create the output folder", out.display()));
    }
    ensure!(out.is_dir(), "--out {}: exists and is not a folder", out.display());
    let empty =
        std::fs::read_dir(out).with_context(|| format!("{}: cannot list the folder", out.display()))?.next().is_none();
    ensure!(
        empty || out.join("work").is_dir(),
        "--out {}: the folder holds other files and is not an unfinished prepare folder; choose a new or empty folder",
        out.display()
    );
    Ok(())
}

fn one_image_size(dir: &Path, names: &[String]) -> Result<bool> {
    let mut sizes = std::collections::BTreeSet::new();
    for name in names {
        let path = dir.join(name);
        sizes.insert(
            image::image_dimensions(&path).with_context(|| format!("{}: not a readable image", path.display()))?,
        );
    }
    Ok(sizes.len() == 1)
}

/// Sharpness of an image: the variance of the Laplacian of its luminance, at most 480
/// pixels on the long side (so that it compares images of one capture, not resolutions).
pub fn sharpness(path: &Path) -> Result<f64> {
    let img = image::open(path).with_context(|| format!("{}: not a readable image", path.display()))?;
    let long = img.width().max(img.height()).max(1);
    let img = if long > 480 {
        img.resize(img.width() * 480 / long, img.height() * 480 / long, image::imageops::Triangle)
    } else {
        img
    };
    let luma = img.to_luma32f();
    let (w, h) = (luma.width() as usize, luma.height() as usize);
    if w < 3 || h < 3 {
        return Ok(0.0);
    }
    let px = |x: usize, y: usize| luma.get_pixel(x as u32, y as u32)[0] as f64;
    let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0.0);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let l = px(x - 1, y) + px(x + 1, y) + px(x, y - 1) + px(x, y + 1) - 4.0 * px(x, y);
            sum += l;
            sum2 += l * l;
            n += 1.0;
        }
    }
    Ok(sum2 / n - (sum / n) * (sum / n))
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn report_blurred(dir: &Path, names: &[String], quiet: bool) -> Result<()> {
    let scores = names.iter().map(|n| sharpness(&dir.join(n))).collect::<Result<Vec<_>>>()?;
    let limit = BLURRED_SHARE * median(&scores);
    let blurred: Vec<&str> = names.iter().zip(&scores).filter(|(_, s)| **s < limit).map(|(n, _)| n.as_str()).collect();
    if !blurred.is_empty() && !quiet {
        let shown: Vec<&str> = blurred.iter().take(5).copied().collect();
        eprintln!(
            "prepare: {} of {} photographs look blurred (sharpness below {BLURRED_SHARE} of the median: {}{}); they are kept, \
             but poses and surfaces are better without them",
            blurred.len(),
            names.len(),
            shown.join(", "),
            if blurred.len() > shown.len() { ", …" } else { "" }
        );
    }
    Ok(())
}

/// Extracts a video's frames into `dir`, keeps the sharpest of each group of
/// [`VIDEO_OVERSAMPLING`] and at most `max_frames`, deletes the rest, and returns the
/// kept names in order.
fn extract_video_frames(video: &Path, dir: &Path, opts: &PrepareOptions) -> Result<Vec<String>> {
    let probe = Command::new(ffprobe(opts))
        .args(["-v", "error", "-show_entries", "format=duration", "-of", "default=noprint_wrappers=1:nokey=1"])
        .arg(video)
        .output()
        .with_context(|| format!("running {}", ffprobe(opts).display()))?;
    let duration: f64 = String::from_utf8_lossy(&probe.stdout).trim().parse().unwrap_or(f64::NAN);
    ensure!(
        probe.status.success() && duration.is_finite() && duration > 0.0,
        "{}: cannot be read as a video (ffprobe: {})",
        video.display(),
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let rate = opts.fps * VIDEO_OVERSAMPLING as f64;
    let expected = (duration * rate).ceil() as usize;
    let mut child = Command::new(&opts.ffmpeg)
        .args(["-nostdin", "-v", "error", "-nostats", "-progress", "pipe:1", "-i"])
        .arg(video)
        .args(["-vf", &format!("fps={rate}"), "-q:v", "2"])
        .arg(dir.join("%06d.jpg"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("running {}", opts.ffmpeg.display()))?;
    let mut progress = stage::progress::Progress::new("frames", expected.max(1), 0, "frames");
    if opts.quiet {
        progress = progress.quiet();
    }
    if let Some(stdout) = child.stdout.take() {
        for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
            if let Some(n) = line.strip_prefix("frame=").and_then(|n| n.trim().parse::<usize>().ok()) {
                progress.update(n.min(expected), n as f64, &[]);
            }
        }
    }
    let output = child.wait_with_output()?;
    ensure!(
        output.status.success(),
        "{}: ffmpeg could not decode the video: {}",
        video.display(),
        String::from_utf8_lossy(&output.stderr).trim()
    );
    let all = list_images(dir)?;
    ensure!(
        all.len() >= 3 * VIDEO_OVERSAMPLING,
        "{}: only {} frames could be extracted at {rate} frames per second; a longer video or a higher --fps is needed",
        video.display(),
        all.len()
    );
    let scores = all.iter().map(|n| sharpness(&dir.join(n))).collect::<Result<Vec<_>>>()?;
    let sharpest: Vec<usize> = (0..all.len())
        .step_by(VIDEO_OVERSAMPLING)
        .map(|start| {
            let end = (start + VIDEO_OVERSAMPLING).min(all.len());
            (start..end).max_by(|&a, &b| scores[a].total_cmp(&scores[b])).unwrap_or(start)
        })
        .collect();
    let kept: Vec<usize> = if sharpest.len() > opts.max_frames {
        (0..opts.max_frames).map(|i| sharpest[i * sharpest.len() / opts.max_frames]).collect()
    } else {
        sharpest
    };
    let keep: std::collections::HashSet<usize> = kept.iter().copied().collect();
    for (i, name) in all.iter().enumerate() {
        if !keep.contains(&i) {
            std::fs::remove_file(dir.join(name)).with_context(|| format!("removing {}", dir.join(name).display()))?;
        }
    }
    Ok(kept.into_iter().map(|i| all[i].clone()).collect())
}

/// Runs COLMAP's subcommands with a progress bar read from their output, the whole output
/// kept in `work/COMMAND.log`.
struct Colmap<'a> {
    exe: &'a Path,
    work: &'a Path,
    quiet: bool,
    /// Images in the capture: the total the progress is counted against.
    images: usize,
    /// Silence after which a command is stopped (see [`PrepareOptions::stall`]).
    stall: std::time::Duration,
}

/// A COLMAP command that printed nothing for too long and was stopped.
#[derive(Debug)]
struct Stalled {
    command: String,
    seconds: u64,
    log: PathBuf,
}

impl std::fmt::Display for Stalled {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "COLMAP's {} printed nothing for {} s and was stopped; its output so far is in {}",
            self.command,
            self.seconds,
            self.log.display()
        )
    }
}

impl std::error::Error for Stalled {}

impl Colmap<'_> {
    /// SIFT features of every listed image, on the CPU, into a fresh database; one OPENCV
    /// camera for all when `single` (one image size, or a video).
    fn extract_features(&self, database: &Path, image_dir: &Path, list: &Path, single: bool) -> Result<()> {
        let _ = std::fs::remove_file(database);
        self.run(
            "feature_extractor",
            &[
                ("database_path", database.display().to_string()),
                ("image_path", image_dir.display().to_string()),
                ("image_list_path", list.display().to_string()),
                ("ImageReader.camera_model", "OPENCV".into()),
                ("ImageReader.single_camera", (single as u8).to_string()),
                ("SiftExtraction.use_gpu", "0".into()),
                ("SiftExtraction.max_image_size", SIFT_MAX_IMAGE_SIZE.to_string()),
                ("SiftExtraction.max_num_features", SIFT_MAX_FEATURES.to_string()),
            ],
        )
    }

    fn match_features(&self, database: &Path, matcher: Matcher) -> Result<()> {
        let mut args = vec![("database_path", database.display().to_string()), ("SiftMatching.use_gpu", "0".into())];
        let command = match matcher {
            Matcher::Exhaustive => {
                // Blocks of 20 images: the same pairs, but progress every few hundred of them.
                args.push(("ExhaustiveMatching.block_size", "20".into()));
                "exhaustive_matcher"
            }
            Matcher::Sequential => {
                args.push(("SequentialMatching.overlap", SEQUENTIAL_OVERLAP.to_string()));
                args.push(("SequentialMatching.quadratic_overlap", "1".into()));
                // Loop detection needs a vocabulary tree, which is not shipped with COLMAP.
                args.push(("SequentialMatching.loop_detection", "0".into()));
                "sequential_matcher"
            }
        };
        self.run(command, &args)
    }

    /// The incremental mapper into a fresh `sparse`; an error that says what helps when it
    /// made no model.
    fn map(&self, database: &Path, image_dir: &Path, sparse: &Path) -> Result<()> {
        let _ = std::fs::remove_dir_all(sparse);
        std::fs::create_dir_all(sparse).with_context(|| format!("creating {}", sparse.display()))?;
        let mapped = self.run(
            "mapper",
            &[
                ("database_path", database.display().to_string()),
                ("image_path", image_dir.display().to_string()),
                ("output_path", sparse.display().to_string()),
            ],
        );
        // The mapper fails when it finds no pair to start from: say what helps.
        largest_model(sparse)?;
        mapped
    }

    /// Undistorts the images of `model` into pinhole images and moves them and the model to
    /// `out/images` and `out/sparse/0`.
    fn undistort(&self, image_dir: &Path, model: &Path, undistorted: &Path, out: &Path) -> Result<()> {
        let _ = std::fs::remove_dir_all(undistorted);
        self.run(
            "image_undistorter",
            &[
                ("image_path", image_dir.display().to_string()),
                ("input_path", model.display().to_string()),
                ("output_path", undistorted.display().to_string()),
                ("output_type", "COLMAP".into()),
            ],
        )?;
        for (from, to) in
            [(undistorted.join("images"), out.join("images")), (undistorted.join("sparse"), out.join("sparse/0"))]
        {
            let _ = std::fs::remove_dir_all(&to);
            std::fs::create_dir_all(to.parent().unwrap_or(out))?;
            std::fs::rename(&from, &to).with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
        }
        Ok(())
    }

    fn run(&self, command: &str, args: &[(&str, String)]) -> Result<()> {
        let log_path = self.work.join(format!("{command}.log"));
        let mut log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
        let mut child = Command::new(self.exe)
            .arg(command)
            .args(args.iter().flat_map(|(k, v)| [format!("--{k}"), v.clone()]))
            // COLMAP's binaries link Qt; without a display it must not try to open one.
            .env("QT_QPA_PLATFORM", "offscreen")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("running {} {command}", self.exe.display()))?;
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        let readers: Vec<_> = [
            child.stdout.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child.stderr.take().map(|s| Box::new(s) as _),
        ]
        .into_iter()
        .flatten()
        .map(|stream| {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(|l| l.ok()) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })
        })
        .collect();
        drop(tx);
        let mut progress =
            stage::progress::Progress::new(&format!("colmap {command}"), self.images.max(1), 0, "images");
        if self.quiet {
            progress = progress.quiet();
        }
        let mut tail = std::collections::VecDeque::new();
        let mut stalled = false;
        loop {
            let line = match rx.recv_timeout(self.stall) {
                Ok(line) => line,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    // Killing the command closes its pipes, which ends the readers.
                    let _ = child.kill();
                    stalled = true;
                    break;
                }
            };
            let _ = writeln!(log, "{line}");
            if let Some(done) = progress_of(&line, self.images) {
                progress.update(done, done as f64, &[]);
            }
            tail.push_back(line);
            if tail.len() > 8 {
                tail.pop_front();
            }
        }
        for r in readers {
            let _ = r.join();
        }
        let status = child.wait()?;
        if stalled {
            return Err(Stalled { command: command.into(), seconds: self.stall.as_secs(), log: log_path }.into());
        }
        if !status.success() {
            let tail: Vec<String> = tail.into_iter().collect();
            bail!(
                "COLMAP's {command} failed ({status}); its last lines:\n  {}\nthe whole output is in {}",
                tail.join("\n  "),
                log_path.display()
            );
        }
        Ok(())
    }
}

/// How many of `images` a COLMAP output line says are done: `Processed file [12/67]`,
/// `Matching image [12/67]`, `Matching block [2/3, 1/3]` (blocks scaled to images),
/// `Undistorting image [12/67]`, or the mapper's `Registering image #38 (12)`.
fn progress_of(line: &str, images: usize) -> Option<usize> {
    if let Some(rest) = line.split("Registering image #").nth(1) {
        let count = rest.split('(').nth(1)?.split(')').next()?.trim().parse::<usize>().ok()?;
        return Some(count.min(images));
    }
    let inside = line.split('[').nth(1)?.split(']').next()?;
    let fraction = |part: &str| -> Option<(usize, usize)> {
        let (done, total) = part.split_once('/')?;
        let (done, total) = (done.trim().parse::<usize>().ok()?, total.trim().parse::<usize>().ok()?);
        (total > 0 && done <= total).then_some((done, total))
    };
    let mut parts = inside.split(',');
    let (a, b) = fraction(parts.next()?)?;
    // Blocks: [row/rows, column/columns], finished row by row.
    let (done, total) = match parts.next().and_then(fraction) {
        Some((c, d)) if a >= 1 => ((a - 1) * d + c, b * d),
        _ => (a, b),
    };
    Some((done * images / total).min(images))
}

/// The model folder under `sparse` with the most registered images, and that count.
fn largest_model(sparse: &Path) -> Result<(PathBuf, usize)> {
    let mut best: Option<(PathBuf, usize)> = None;
    for entry in std::fs::read_dir(sparse).with_context(|| format!("{}: cannot list", sparse.display()))?.flatten() {
        let images = entry.path().join("images.bin");
        let Ok(bytes) = std::fs::read(&images) else { continue };
        // images.bin starts with the number of registered images (u64, little-endian).
        let Some(head) = bytes.get(..8) else { continue };
        let count = u64::from_le_bytes(head.try_into().unwrap_or([0; 8])) as usize;
        if best.as_ref().is_none_or(|(_, n)| count > *n) {
            best = Some((entry.path(), count));
        }
    }
    best.ok_or_else(|| {
        anyhow::anyhow!(
            "COLMAP's mapper built no model in {}: the images could not be matched into one scene; \
             what helps: more overlap between neighbouring views (every part of the scene in 3 or more), \
             texture in view, slower motion or a higher --fps for video, or --matcher exhaustive",
            sparse.display()
        )
    })
}

fn check_registered(registered: usize, images: usize, matcher: Matcher) -> Result<()> {
    let needed = ((images as f64 * MIN_REGISTERED_SHARE).ceil() as usize).max(3);
    ensure!(
        registered >= needed,
        "COLMAP posed only {registered} of {images} images in its largest model (at least {needed} are needed); \
         what helps: more overlap between neighbouring views (every part of the scene in 3 or more), texture in view, \
         slower motion or a higher --fps for video{}",
        if matcher == Matcher::Sequential {
            ", or --matcher exhaustive if the images are not in capture order"
        } else {
            ""
        }
    );
    Ok(())
}

/// How well one scene's camera poses match another's after the best similarity transform
/// (structure from motion poses a scene in its own frame and scale).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PoseComparison {
    /// Frames paired with one of the reference.
    pub matched: usize,
    /// Frames of the reference with no match.
    pub unmatched: usize,
    /// Median camera-centre error, as a share of the reference cameras' spread (the
    /// largest distance between two of its camera centres).
    pub median_centre_error: f64,
    pub max_centre_error: f64,
    /// Median angle between the aligned and the reference camera orientations, degrees.
    pub median_rotation_deg: f64,
    pub max_rotation_deg: f64,
    /// The scale of the similarity (reference units per unit of `scene`).
    pub scale: f64,
}

/// How the frames of a dataset and of its reference are paired.
#[derive(Clone, Copy, Debug)]
pub enum Pairing {
    /// By image file name.
    ByName,
    /// `scene` was prepared from a video made of the reference's frames, shown
    /// `reference_fps` per second in the reference's order, and extracted at `rate` per
    /// second: its frame `NNNNNN.jpg` shows the reference's frame ⌊(NNNNNN − 1) / rate ·
    /// reference_fps⌋.
    ByTime { rate: f64, reference_fps: f64 },
}

/// Compares `scene`'s poses with `reference`'s after the best similarity transform.
pub fn compare_poses(scene: &data::Scene, reference: &data::Scene, pairing: Pairing) -> Result<PoseComparison> {
    let pairs: Vec<(&data::Frame, &data::Frame)> = match pairing {
        Pairing::ByName => {
            let key = |f: &data::Frame| {
                f.image_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
            };
            let by_name: std::collections::HashMap<String, &data::Frame> =
                scene.frames.iter().map(|f| (key(f), f)).collect();
            reference.frames.iter().filter_map(|r| by_name.get(&key(r)).map(|s| (*s, r))).collect()
        }
        Pairing::ByTime { rate, reference_fps } => {
            ensure!(
                rate.is_finite() && rate > 0.0 && reference_fps.is_finite() && reference_fps > 0.0,
                "frame rates {rate} and {reference_fps}: both must be positive"
            );
            scene
                .frames
                .iter()
                .filter_map(|s| {
                    let n: usize = s.image_path.file_stem()?.to_str()?.parse().ok()?;
                    // Half an extracted frame's time absorbs the encoder's rounding of timestamps.
                    let t = (n.checked_sub(1)? as f64 + 0.5) / rate;
                    reference.frames.get((t * reference_fps).floor() as usize).map(|r| (s, r))
                })
                .collect()
        }
    };
    ensure!(
        pairs.len() >= 3,
        "{} and {}: only {} frames could be paired ({}); at least 3 are needed to align the poses",
        scene.source.display(),
        reference.source.display(),
        pairs.len(),
        match pairing {
            Pairing::ByName => "by image file name",
            Pairing::ByTime { .. } => "by their time in the video",
        }
    );
    let src: Vec<_> = pairs.iter().map(|(s, _)| s.pose.center()).collect();
    let dst: Vec<_> = pairs.iter().map(|(_, r)| r.pose.center()).collect();
    let fit = geom::align::fit_similarity(&src, &dst).context("the camera centres have no extent to align")?;
    let spread = dst.iter().flat_map(|a| dst.iter().map(move |b| (*a - *b).length())).fold(0.0f64, f64::max);
    let rotation = glam::DMat3::from_quat(fit.rotation);
    let mut centre: Vec<f64> = src.iter().zip(&dst).map(|(s, d)| (fit.apply(*s) - *d).length() / spread).collect();
    let mut angle: Vec<f64> = pairs
        .iter()
        .map(|(s, r)| {
            let aligned = glam::DQuat::from_mat3(&(rotation * s.pose.rotation));
            aligned.angle_between(glam::DQuat::from_mat3(&r.pose.rotation)).to_degrees()
        })
        .collect();
    centre.sort_by(f64::total_cmp);
    angle.sort_by(f64::total_cmp);
    Ok(PoseComparison {
        matched: pairs.len(),
        unmatched: reference.frames.len().saturating_sub(pairs.len()),
        median_centre_error: median(&centre),
        max_centre_error: centre.last().copied().unwrap_or(0.0),
        median_rotation_deg: median(&angle),
        max_rotation_deg: angle.last().copied().unwrap_or(0.0),
        scale: fit.scale,
    })
}

#[cfg(test)]
#[path = "prepare_tests.rs"]
mod tests;
