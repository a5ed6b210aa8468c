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
    /// Prior configuration file (TOML, as in a prior run's config.toml) instead of the preset; --quality does not scale it.
    #[arg(long)]
    prior_config: Option<PathBuf>,
    /// Surface configuration file (TOML, as in a surface run's config.toml) instead of the preset; --quality does not scale it.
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
}

/// The pipeline's options: the presets (or configuration files), scaled by the quality,
/// then the cues and counts asked for.
fn options(args: &ReconstructArgs) -> Result<pipeline::Options> {
    let StageData { data: path, downscale, seed } = &args.stage;
    let preset = args.preset.or_load(path, *downscale)?;
    let mut opts = pipeline::Options {
        out: args.out.clone(),
        prior: prior::config::PriorConfig::preset(preset.prior()),
        surface: surface::SurfaceConfig::preset(preset.surface()),
        gt: args.gt.clone(),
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
    pipeline::Quality::from(args.quality).apply(&mut opts.prior, &mut opts.surface);
    if let Some(f) = &args.prior_config {
        opts.prior = read_prior_config(f)?;
    }
    if let Some(f) = &args.surface_config {
        opts.surface = read_surface_config(f)?;
    }
    if args.sensor_depth {
        opts.surface.sensor_depth.enabled = true;
        if opts.prior.depth_weight == 0.0 {
            opts.prior.depth_weight = 0.1;
        }
    }
    if args.mono {
        opts.surface.mono.enabled = true;
    }
    if let Some(n) = args.prior_iters {
        opts.prior.iterations = n;
    }
    if let Some(n) = args.surface_iters {
        opts.surface.iterations = n;
    }
    if let Some(n) = args.mesh_res {
        opts.surface.mesh_resolution = n;
    }
    Ok(opts)
}

/// Everything the run will need that can be checked before the prior is trained: the
/// mesh resolution and both configurations, the ground truth (a mesh with faces, finite and
/// of a sensible size) and the images (large enough for the held-out metrics). Each of these
/// used to fail only after both stages had trained.
fn check_before_training(args: &ReconstructArgs, opts: &pipeline::Options) -> Result<()> {
    if let Some(n) = args.mesh_res {
        anyhow::ensure!(n >= 8, "--mesh-res {n}: the mesh needs at least 8 grid points along the box's longest side");
    }
    opts.prior.validate().map_err(|e| anyhow::anyhow!("the prior's configuration: {e}"))?;
    opts.surface.validate().map_err(|e| anyhow::anyhow!("the surface's configuration: {e}"))?;
    if let Some(gt) = &opts.gt {
        let m = geom::read_mesh(gt).context("--gt")?;
        m.validate().map_err(|e| anyhow::anyhow!("--gt {}: {e}", gt.display()))?;
        anyhow::ensure!(!m.faces.is_empty(), "--gt {}: the mesh has no faces to evaluate against", gt.display());
    }
    let StageData { data, downscale, .. } = &args.stage;
    let scene = data::load(data, &data::LoadOptions { decode: false, downscale: *downscale, ..Default::default() })?;
    check_heldout_size(&scene, *downscale)
}

pub fn run(args: ReconstructArgs) -> Result<()> {
    let opts = options(&args)?;
    check_before_training(&args, &opts)?;
    let report = pipeline::reconstruct(&args.stage.data, &opts)?;
    println!("{report}");
    Ok(())
}
