//! `nerfprior`: the command-line front end. It parses arguments, calls one library
//! function per command and maps errors to exit codes (1 for bad input or a failed run,
//! 2 for bad usage, as clap does). All logic lives in the library crates.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "nerfprior",
    version,
    about = "Surface reconstruction of rooms and objects from posed photographs, with a NeRF prior (NeRFPrior, CVPR 2025)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthKind {
    /// An indoor room seen from inside, like a hand-held scan.
    Room,
    /// An object on a textured ground, seen from cameras on a sphere.
    Object,
}

#[derive(Subcommand)]
enum Command {
    /// Detect a dataset's format and print its frames, cameras, bounds, normalisation, cues and warnings.
    Inspect {
        /// A dataset folder or file (transforms*.json, cameras.npz, COLMAP model, Neural RGB-D, 7-Scenes frames).
        path: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Integer image downscale factor (1 = full resolution).
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Hold out every N-th frame for evaluation (0 = none) unless the dataset has a test split.
        #[arg(long, default_value_t = 8)]
        holdout_every: usize,
    },
    /// Generate a built-in synthetic scene with exact ground truth (images, depth, normals,
    /// masks, mesh), written as transforms.json and in the MonoSDF layout (DIR/monosdf).
    Synth {
        /// Which scene.
        #[arg(value_enum)]
        kind: SynthKind,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Number of views [default: 80 for room, 60 for object].
        #[arg(long)]
        views: Option<usize>,
        /// Image width in pixels.
        #[arg(long, default_value_t = 320)]
        width: u32,
        /// Image height in pixels.
        #[arg(long, default_value_t = 240)]
        height: u32,
        /// Random seed (textures, camera jitter, furniture placement).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Score a mesh against a ground-truth mesh with a named protocol (world frame, metres
    /// for rooms): accuracy, completeness, Chamfer, normal consistency, precision, recall,
    /// F-score, and the same on objects alone when the ground truth has part labels.
    Eval {
        /// The predicted mesh (.ply or .obj).
        #[arg(long)]
        mesh: PathBuf,
        /// The ground-truth mesh (.ply or .obj).
        #[arg(long)]
        gt: PathBuf,
        /// The dataset whose cameras (and bounds) cull both meshes; needed by neural-rgbd and replica.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// neural-rgbd, replica, scannet or dtu-like.
        #[arg(long)]
        protocol: String,
        /// neural-rgbd: views in which a vertex must be observed for its faces to count [default: 1].
        #[arg(long)]
        min_views: Option<u32>,
        /// Seed of the surface sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Where the metrics JSON is written [default: MESH with extension .eval.json].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Train the NeRF prior (TensoRF-style radiance field) on a dataset; writes the frozen
    /// prior, checkpoints, held-out renders and metrics.json into the output folder.
    Prior {
        /// The dataset (any supported format).
        data: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// indoor or object [default: from where the cameras are].
        #[arg(long)]
        preset: Option<String>,
        /// A full configuration file (TOML, every field; see crates/prior/presets) used instead of the preset.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Training iterations [default: the preset's].
        #[arg(long)]
        iters: Option<usize>,
        /// Rays per batch [default: the preset's].
        #[arg(long)]
        batch: Option<usize>,
        /// Integer image downscale factor.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Continue from the checkpoint in the output folder.
        #[arg(long)]
        resume: bool,
        /// Steps between checkpoints.
        #[arg(long, default_value_t = 500)]
        checkpoint_every: usize,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Benchmarks, each figure next to a reference measured in the same run.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// The main job on the built-in room: generate it and reconstruct it (for now: generate
    /// the scene, load it back and print its summary).
    Demo {
        /// Output folder.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Engine hot paths: SDF field, NeuS MLP, TensoRF lookup, dense layers vs plain gemm, hash grid vs pure gather.
    Engine {
        /// Measure only this many threads [default: 1 and 2].
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON object {"results": [...]}.
        #[arg(long)]
        json: bool,
        /// Batch size factor (1.0 = the documented sizes; smaller for a quick look).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
    },
}

fn synth_config(kind: SynthKind, views: Option<usize>, width: u32, height: u32, seed: u64) -> synth::SynthConfig {
    let mut cfg = match kind {
        SynthKind::Room => synth::SynthConfig::room(),
        SynthKind::Object => synth::SynthConfig::object(),
    };
    if let Some(v) = views {
        cfg.views = v;
    }
    cfg.width = width;
    cfg.height = height;
    cfg.seed = seed;
    cfg
}

fn inspect(path: &std::path::Path, opts: &data::LoadOptions) -> Result<data::inspect::Inspection> {
    let scene = data::load(path, opts)?;
    Ok(data::inspect::Inspection::of(&scene))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Inspect { path, json, downscale, holdout_every } => {
            let opts = data::LoadOptions { downscale, decode: false, holdout_every, ..Default::default() };
            let report = inspect(&path, &opts)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{report}");
            }
        }
        Command::Synth { kind, out, views, width, height, seed } => {
            let cfg = synth_config(kind, views, width, height, seed);
            let summary = synth::write(&synth::generate(&cfg), &out)
                .with_context(|| format!("writing the scene to {}", out.display()))?;
            println!("{summary}");
        }
        Command::Eval { mesh, gt, scene, protocol, min_views, seed, out, json } => {
            let mut protocol: eval::Protocol = protocol.parse()?;
            if let (Some(n), eval::Protocol::NeuralRgbd(p)) = (min_views, &mut protocol) {
                p.min_views = n;
            }
            let (views, bounds) = match &scene {
                Some(path) => {
                    let s =
                        data::load(path, &data::LoadOptions { decode: false, holdout_every: 0, ..Default::default() })?;
                    (s.frames.iter().map(|f| eval::View::new(f.intrinsics, f.pose)).collect(), Some(s.bounds))
                }
                None => (Vec::new(), None),
            };
            let metrics = eval::evaluate_files(&mesh, &gt, &views, bounds, &protocol, seed)?;
            let text = serde_json::to_string_pretty(&metrics)?;
            let out = out.unwrap_or_else(|| mesh.with_extension("eval.json"));
            geom::write_atomic(&out, text.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
            if json {
                println!("{text}");
            } else {
                println!("{metrics}");
                println!("metrics written to {}", out.display());
            }
        }
        Command::Prior {
            data: path,
            out,
            preset,
            config: config_file,
            iters,
            batch,
            downscale,
            resume,
            checkpoint_every,
            seed,
        } => {
            let scene = data::load(&path, &data::LoadOptions { downscale, ..Default::default() })?;
            let preset = match preset {
                Some(p) => p.parse()?,
                None if scene.kind == data::SceneKind::Indoor => prior::config::Preset::Indoor,
                None => prior::config::Preset::Object,
            };
            let mut config = match &config_file {
                Some(f) => {
                    let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
                    prior::config::PriorConfig::from_toml(&text, &f.display().to_string())?
                }
                None => prior::config::PriorConfig::preset(preset),
            };
            if let Some(n) = iters {
                config.iterations = n;
            }
            if let Some(b) = batch {
                config.batch_rays = b;
            }
            let opts = prior::run::RunOptions {
                out: out.clone(),
                config,
                seed,
                resume,
                checkpoint_every,
                renders: true,
                quiet: false,
            };
            let m = prior::run::run(&scene, &opts)?;
            println!("{}", serde_json::to_string_pretty(&m)?);
            println!("prior written to {}", out.join("prior.safetensors").display());
        }
        Command::Bench { what: BenchWhat::Engine { threads, json, scale } } => {
            let counts = match threads {
                Some(t) => vec![t],
                None => vec![1, 2],
            };
            let mut results = Vec::new();
            for t in counts {
                let r = engine::bench::run(t, scale);
                if !json {
                    print!("{r}");
                }
                results.push(r);
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&engine::bench::BenchReport { results })?);
            }
        }
        Command::Demo { out } => {
            let cfg = synth::SynthConfig::room();
            let t = std::time::Instant::now();
            let summary = synth::write(&synth::generate(&cfg), &out)
                .with_context(|| format!("writing the scene to {}", out.display()))?;
            println!("{summary}");
            println!("generated in {:.1} s; loading it back:\n", t.elapsed().as_secs_f64());
            let report = inspect(&out, &data::LoadOptions { decode: true, ..Default::default() })?;
            print!("{report}");
        }
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
