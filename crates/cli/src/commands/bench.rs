//! `nerfprior bench`: benchmarks, each figure beside a reference measured in the same run.

use super::Quality;
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(clap::Subcommand)]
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
    /// The scene suite: generate it (or take a folder of scenes), reconstruct every scene
    /// from its photographs alone and score it (neural-rgbd protocol); per scene, mean and
    /// worst.
    Suite(SuiteArgs),
    /// How well a dataset's camera poses (e.g. from `prepare`) match a reference's, after
    /// the best similarity transform: camera-centre error as a share of the reference
    /// cameras' spread, and orientation error; frames paired by image file name or, with
    /// --reference-fps, by their time in the video.
    Poses {
        /// The dataset whose poses are measured.
        data: PathBuf,
        /// The dataset with the reference poses.
        reference: PathBuf,
        /// DATA was prepared from a video made of the reference's frames at this many per
        /// second (in the reference's order): frames are paired by their time in the video
        /// instead of by file name.
        #[arg(long, value_name = "FPS")]
        reference_fps: Option<f64>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Which of a member's two layouts the pipeline trains on.
#[derive(Clone, Copy, clap::ValueEnum)]
enum SuiteLayout {
    /// MonoSDF's cameras.npz with the scene's own normalisation (the paper's setting).
    Monosdf,
    /// transforms.json with poses and intrinsics only (bounds from the photographs).
    Transforms,
}

#[derive(clap::Args)]
struct SuiteArgs {
    /// Output folder: the generated scenes under scenes/, one run folder per scene.
    #[arg(long, default_value = "runs/suite")]
    out: PathBuf,
    /// Take the scenes in this folder (one member folder each, as `synth suite` writes)
    /// instead of generating them.
    #[arg(long)]
    from: Option<PathBuf>,
    /// How many members to generate (the first is the built-in room).
    #[arg(long, default_value_t = 8)]
    scenes: usize,
    /// The suite's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A folder of OBJ/PLY meshes the procedural rooms may place as sculptures.
    #[arg(long)]
    meshes: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = SuiteLayout::Monosdf)]
    layout: SuiteLayout,
    /// Views, width and height of every generated member in place of its own.
    #[arg(long)]
    views: Option<usize>,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    #[arg(long, value_enum, default_value_t = Quality::Fast)]
    quality: Quality,
    /// Prior iterations of every scene [default: the preset's, scaled by --quality].
    #[arg(long)]
    prior_iters: Option<usize>,
    /// Surface iterations of every scene [default: the preset's, scaled by --quality].
    #[arg(long)]
    surface_iters: Option<usize>,
    /// Marching-cubes resolution of every scene [default: the preset's].
    #[arg(long)]
    mesh_res: Option<usize>,
    /// Prior keys to change in every scene, on top of its kind's preset (a TOML file).
    #[arg(long)]
    prior_config: Option<PathBuf>,
    /// Surface keys to change in every scene, on top of its kind's preset (a TOML file).
    #[arg(long)]
    surface_config: Option<PathBuf>,
    /// Print one JSON object {"scenes": [...], "mean": {...}, "worst": {...}}.
    #[arg(long)]
    json: bool,
}

/// The member folders of a suite folder, in name order.
fn member_folders(dir: &std::path::Path) -> Result<Vec<PathBuf>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--from {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| synth::suite::MemberPaths::of(p).is_complete())
        .collect();
    dirs.sort();
    anyhow::ensure!(
        !dirs.is_empty(),
        "--from {}: no suite members in it (folders with scene.json and gt/mesh_gt.ply, as `nerfprior synth suite` writes)",
        dir.display()
    );
    Ok(dirs)
}

fn suite(args: SuiteArgs) -> Result<()> {
    for (flag, v) in [("--prior-iters", args.prior_iters), ("--surface-iters", args.surface_iters)] {
        anyhow::ensure!(v != Some(0), "{flag} 0: a stage needs at least one iteration");
    }
    if let Some(n) = args.mesh_res {
        anyhow::ensure!(n >= 8, "--mesh-res {n}: the mesh needs at least 8 grid points along the box's longest side");
    }
    let overlay = |flag: &str, path: &Option<PathBuf>| -> Result<Option<(String, String)>> {
        path.as_ref()
            .map(|p| {
                let text = std::fs::read_to_string(p).with_context(|| format!("{flag} {}", p.display()))?;
                Ok((format!("{flag} {}", p.display()), text))
            })
            .transpose()
    };
    let (layout, data): (&str, fn(synth::suite::MemberPaths) -> PathBuf) = match args.layout {
        SuiteLayout::Monosdf => ("monosdf", |p| p.monosdf),
        SuiteLayout::Transforms => ("transforms", |p| p.transforms),
    };
    let opts = pipeline::suite::SuiteOptions {
        out: args.out.join(format!("runs-{layout}")),
        quality: args.quality.into(),
        prior_iters: args.prior_iters,
        surface_iters: args.surface_iters,
        mesh_res: args.mesh_res,
        prior_overlay: overlay("--prior-config", &args.prior_config)?,
        surface_overlay: overlay("--surface-config", &args.surface_config)?,
        seed: args.seed,
        quiet: false,
    };
    pipeline::suite::check(&opts)?;
    let dirs = match &args.from {
        Some(dir) => {
            anyhow::ensure!(
                args.views.is_none() && args.width.is_none() && args.height.is_none() && args.meshes.is_none(),
                "--views, --width, --height and --meshes shape generated scenes; --from takes scenes as they are"
            );
            member_folders(dir)?
        }
        None => {
            let sizes = synth::suite::Sizes { views: args.views, width: args.width, height: args.height };
            let members = super::synth::suite_members(args.scenes, args.seed, sizes)?;
            let meshes = args.meshes.as_deref().map(super::synth::read_meshes).transpose()?.unwrap_or_default();
            super::synth::write_suite(&members, &meshes, &args.out.join("scenes"))?
        }
    };
    // Every layout of a member is scored in the declared layout's box, so that the
    // poses-only twin's box from the photographs cannot cut ground truth out of its score.
    let scenes = dirs
        .iter()
        .map(|d| {
            let p = synth::suite::MemberPaths::of(d);
            let declared = data::load(&p.monosdf, &data::LoadOptions { decode: false, ..Default::default() })
                .with_context(|| format!("reading the declared box of {}", p.monosdf.display()))?;
            Ok(pipeline::suite::SuiteScene {
                name: d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                gt: p.mesh_gt.clone(),
                eval_bounds: Some(declared.bounds),
                data: data(p),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let report = pipeline::suite::run(&scenes, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
        if let Some(w) = report.worst_scene() {
            let page = opts.out.join(&w.name).join("report.html");
            println!("worst F @ 5 cm: {} ({}: its mesh's error from the held-out cameras)", w.name, page.display());
        }
    }
    Ok(())
}

/// The most threads a measurement starts (more than any machine it is meant for).
const MAX_THREADS: usize = 1024;
/// Peak memory of `bench engine` besides its batches, and per unit of `--scale` (measured
/// with one thread: 97 MB at 0.05, 218 MB at 0.2; rounded up).
const BASE_BYTES: u64 = 64 << 20;
const BYTES_PER_SCALE: u64 = 1 << 30;

pub fn run(args: BenchArgs) -> Result<()> {
    let (threads, json, scale) = match args.what {
        BenchWhat::Engine { threads, json, scale } => (threads, json, scale),
        BenchWhat::Suite(s) => return suite(s),
        BenchWhat::Poses { data, reference, reference_fps, json } => {
            return poses(&data, &reference, reference_fps, json)
        }
    };
    if let Some(t) = threads {
        anyhow::ensure!(
            (1..=MAX_THREADS).contains(&t),
            "--threads {t}: a measurement takes 1 to {MAX_THREADS} threads"
        );
    }
    anyhow::ensure!(
        scale.is_finite() && scale > 0.0,
        "--scale {scale}: the batch size factor must be a positive number (1.0 = the documented sizes)"
    );
    let needed = BASE_BYTES as f64 + scale * BYTES_PER_SCALE as f64;
    geom::MemoryBudget::get()
        .and_then(|b| b.check(&format!("--scale {scale}"), (needed < u64::MAX as f64).then_some(needed as u64)))
        .map_err(anyhow::Error::msg)?;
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
    Ok(())
}

fn poses(data: &std::path::Path, reference: &std::path::Path, reference_fps: Option<f64>, json: bool) -> Result<()> {
    let pairing = match reference_fps {
        None => pipeline::prepare::Pairing::ByName,
        Some(fps) => {
            anyhow::ensure!(fps.is_finite() && fps > 0.0, "--reference-fps {fps}: frames per second must be positive");
            let summary = data.join("prepare.json");
            let text = std::fs::read_to_string(&summary).with_context(|| {
                format!("--reference-fps needs {} (DATA as `prepare` wrote it from a video)", summary.display())
            })?;
            let prepared: pipeline::prepare::Prepared =
                serde_json::from_str(&text).with_context(|| format!("{}: not a prepare summary", summary.display()))?;
            let rate = prepared.video_rate.with_context(|| {
                format!(
                    "--reference-fps: {} was prepared from photographs, not a video; pair by name instead",
                    data.display()
                )
            })?;
            pipeline::prepare::Pairing::ByTime { rate, reference_fps: fps }
        }
    };
    let opts = data::LoadOptions { decode: false, ..Default::default() };
    let scene = data::load(data, &opts).with_context(|| format!("loading {}", data.display()))?;
    let truth = data::load(reference, &opts).with_context(|| format!("loading {}", reference.display()))?;
    let c = pipeline::prepare::compare_poses(&scene, &truth, pairing)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        println!(
            "{} frames paired ({} of the reference unpaired)\ncamera centres: median {:.2} %, max {:.2} % of the reference cameras' spread\norientations: median {:.2}°, max {:.2}°\nscale: {:.4} reference units per unit",
            c.matched,
            c.unmatched,
            100.0 * c.median_centre_error,
            100.0 * c.max_centre_error,
            c.median_rotation_deg,
            c.max_rotation_deg,
            c.scale
        );
    }
    Ok(())
}
