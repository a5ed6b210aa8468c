//! `nerfprior prepare`: photographs or a video to a posed dataset, with COLMAP.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PrepareArgs {
    /// A folder of photographs (or a folder with an images/ folder), or a video file.
    input: PathBuf,
    /// The dataset folder to write (new, empty, or an unfinished one, which is resumed).
    #[arg(long)]
    out: PathBuf,
    /// Frames per second kept from a video (the sharpest of every three extracted).
    #[arg(long, default_value_t = 2.0)]
    fps: f64,
    /// At most this many frames from a video, evenly over its length.
    #[arg(long, default_value_t = 300)]
    max_frames: usize,
    /// Which image pairs COLMAP matches [default: sequential for a video or more than 150
    /// photographs (in capture order), else exhaustive].
    #[arg(long, value_enum)]
    matcher: Option<Matcher>,
    /// The COLMAP executable.
    #[arg(long, default_value = "colmap")]
    colmap: PathBuf,
    /// The ffmpeg executable (ffprobe is looked for beside it).
    #[arg(long, default_value = "ffmpeg")]
    ffmpeg: PathBuf,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Matcher {
    Exhaustive,
    Sequential,
}

pub fn run(args: PrepareArgs) -> Result<()> {
    let matcher = args.matcher.map(|m| match m {
        Matcher::Exhaustive => pipeline::prepare::Matcher::Exhaustive,
        Matcher::Sequential => pipeline::prepare::Matcher::Sequential,
    });
    let opts = pipeline::prepare::PrepareOptions {
        colmap: args.colmap,
        ffmpeg: args.ffmpeg,
        fps: args.fps,
        max_frames: args.max_frames,
        matcher,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let p = pipeline::prepare::prepare(&args.input, &args.out, &opts)?;
    println!(
        "{} of {} images posed ({} matching), {} sparse points, in {:.0} s -> {} (COLMAP layout: images/, sparse/0/)",
        p.registered,
        p.images,
        p.matcher.name(),
        p.sparse_points,
        t.elapsed().as_secs_f64(),
        args.out.display()
    );
    println!("up axis {}; scale {}", p.up_axis, p.scale);
    Ok(())
}
