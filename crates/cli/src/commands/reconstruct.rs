//! `nerfprior reconstruct`: prior, surface, mesh and evaluation of a dataset, resumable.

use super::{check_heldout_size, read_prior_config, read_surface_config, PresetArg, Quality, StageData};
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReconstructArgs {
    #[command(flatten)]
    stage: StageData,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    preset: PresetArg,
    /// Ground-truth mesh (world frame) to evaluate against.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Evaluation protocol for --gt: neural-rgbd, replica, scannet, dtu-like.
    #[arg(long, default_value = "neural-rgbd")]
    protocol: String,
    /// fast, balanced (2× surface iterations, 384³ mesh) or best (4×, 512³).
    #[arg(long, value_enum, default_value_t = Quality::Fast)]
    quality: Quality,
    /// Prior iterations [default: the preset's, scaled by --quality].
    #[arg(long)]
    prior_iters: Option<usize>,
    /// Surface iterations [default: the preset's, scaled by --quality].
    #[arg(long)]
    surface_iters: Option<usize>,
    /// Marching-cubes resolution (points along the longest side) [default: 256, more with --quality].
    #[arg(long)]
    mesh_res: Option<usize>,
    /// Prior configuration file (TOML): the keys that differ from its `base` preset, or from the preset; --quality does not scale it.
    #[arg(long)]
    prior_config: Option<PathBuf>,
    /// Surface configuration file (TOML): the keys that differ from its `base` preset, or from the preset; --quality does not scale it.
    #[arg(long)]
    surface_config: Option<PathBuf>,
    /// Use the dataset's metric depth maps (RGB-D captures): as supervision of the surface (the paper's "+depth") and of the prior (its depth_weight, 0.1 unless the prior configuration sets one).
    #[arg(long)]
    sensor_depth: bool,
    /// Supervise the surface with the dataset's monocular cues (the paper's "+mono", after MonoSDF): its depth maps up to a per-image scale and shift, and its normals (e.g. MonoSDF's *_depth.npy and *_normal.npy).
    #[arg(long)]
    mono: bool,
    /// Train the surface preset as it is, without the changes the trained prior's survey calls for (an inverted start where the prior stops nearly every training ray inside its box, or most of those it stops at the box's far faces, and the cameras were taken for an object capture; the prior's geometry trusted where its rays stop sharply).
    #[arg(long)]
    keep_preset: bool,
    /// Also write the final mesh here, its format by the extension: .ply, .obj or .glb
    /// (binary glTF, for web viewers and 3D tools).
    #[arg(long)]
    export: Option<PathBuf>,
}

/// The pipeline's options: the presets (or configuration files), scaled by the quality,
/// then the cues and counts asked for.
fn options(args: &ReconstructArgs, scene: &data::Scene) -> Result<pipeline::Options> {
    let StageData { downscale, seed, .. } = &args.stage;
    let preset = args.preset.or_scene(scene);
    let quality = pipeline::Quality::from(args.quality);
    // Each stage: its preset or file, the quality (not for a file), then the flags.
    let prior = match &args.prior_config {
        Some(f) => read_prior_config(f, preset)?,
        None => {
            let mut l = prior::config::PriorConfig::layered(preset.prior());
            quality.apply_prior(&mut l);
            l
        }
    };
    let surface = match &args.surface_config {
        Some(f) => read_surface_config(f, preset)?,
        None => {
            let mut l = surface::SurfaceConfig::layered(preset.surface());
            quality.apply_surface(&mut l);
            l
        }
    };
    let mut opts = pipeline::Options {
        out: args.out.clone(),
        prior,
        surface,
        gt: args.gt.clone(),
        eval_bounds: None,
        protocol: args.protocol.parse()?,
        downscale: *downscale,
        seed: *seed,
        quiet: false,
        adapt: if args.keep_preset || args.surface_config.is_some() {
            pipeline::Adapt::default()
        } else {
            pipeline::Adapt { start: args.preset.preset.is_none(), trust: !args.sensor_depth }
        },
    };
    if args.sensor_depth {
        opts.surface.change("--sensor-depth", |c| c.sensor_depth.enabled = true);
        opts.prior.change("--sensor-depth", |c| {
            if c.depth_weight == 0.0 {
                c.depth_weight = 0.1;
            }
        });
    }
    if args.mono {
        opts.surface.change("--mono", |c| c.mono.enabled = true);
    }
    if let Some(n) = args.prior_iters {
        opts.prior.change("--prior-iters", |c| c.iterations = n);
    }
    if let Some(n) = args.surface_iters {
        opts.surface.change("--surface-iters", |c| c.iterations = n);
    }
    if let Some(n) = args.mesh_res {
        opts.surface.change("--mesh-res", |c| c.mesh_resolution = n);
    }
    Ok(opts)
}

/// Everything the run will need that can be checked before the prior is trained: the
/// mesh resolution and both configurations, the ground truth (a mesh with faces, finite and
/// of a sensible size) and the images (large enough for the held-out metrics). Each of these
/// used to fail only after both stages had trained.
fn check_before_training(args: &ReconstructArgs, opts: &pipeline::Options, scene: &data::Scene) -> Result<()> {
    if let Some(n) = args.mesh_res {
        anyhow::ensure!(n >= 8, "--mesh-res {n}: the mesh needs at least 8 grid points along the box's longest side");
    }
    opts.prior.config.validate().map_err(|e| anyhow::anyhow!("the prior's configuration: {e}"))?;
    opts.surface.config.validate().map_err(|e| anyhow::anyhow!("the surface's configuration: {e}"))?;
    let budget = geom::MemoryBudget::get().map_err(anyhow::Error::msg)?;
    opts.prior.config.check_memory(&budget).map_err(anyhow::Error::msg)?;
    opts.surface.config.check_memory(&budget).map_err(anyhow::Error::msg)?;
    if let Some(gt) = &opts.gt {
        let m = geom::read_mesh(gt).context("--gt")?;
        m.validate().map_err(|e| anyhow::anyhow!("--gt {}: {e}", gt.display()))?;
        anyhow::ensure!(!m.faces.is_empty(), "--gt {}: the mesh has no faces to evaluate against", gt.display());
    }
    if let Some(path) = &args.export {
        geom::check_mesh_extension(path).context("--export")?;
    }
    check_heldout_size(scene, args.stage.downscale)
}

pub fn run(args: ReconstructArgs) -> Result<()> {
    // The dataset without its images: where the cameras are (the preset) and the image sizes.
    let StageData { data, downscale, .. } = &args.stage;
    let scene = data::load(data, &data::LoadOptions { decode: false, downscale: *downscale, ..Default::default() })?;
    let opts = options(&args, &scene)?;
    check_before_training(&args, &opts, &scene)?;
    let report = pipeline::reconstruct(&args.stage.data, &opts)?;
    println!("{report}");
    if let Some(path) = &args.export {
        let mesh = geom::read_mesh(&report.mesh).with_context(|| format!("reading {}", report.mesh.display()))?;
        geom::write_mesh(path, &mesh).context("--export")?;
        println!("mesh exported -> {}", path.display());
    }
    Ok(())
}
