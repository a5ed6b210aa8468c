//! `nerfprior visibility-check`: the visibility checks measured against the scene's depth.

use super::load_prior;
use anyhow::Result;
use clap::ValueEnum;
use std::path::PathBuf;

/// `--sources`: [`surface::multiview::Sources`] by name.
#[derive(Clone, Copy, ValueEnum)]
pub enum Sources {
    Nearest,
    Random,
}

impl From<Sources> for surface::multiview::Sources {
    fn from(s: Sources) -> Self {
        match s {
            Sources::Nearest => surface::multiview::Sources::Nearest,
            Sources::Random => surface::multiview::Sources::Random,
        }
    }
}

#[derive(clap::Args)]
pub struct VisibilityArgs {
    /// A dataset with metric depth maps (e.g. the built-in room).
    data: PathBuf,
    /// The prior's run folder (or its prior.safetensors).
    #[arg(long)]
    prior: PathBuf,
    /// Reference points (random training pixels with depth).
    #[arg(long, default_value_t = 4000)]
    points: usize,
    /// Source views per reference view.
    #[arg(long, default_value_t = 3)]
    k: usize,
    /// nearest (the K views training uses) or random (K random training views: wider
    /// baselines, more occlusion).
    #[arg(long, value_enum, default_value_t = Sources::Random)]
    sources: Sources,
    /// Half-length Δ of the prior's rendered interval (normalised units).
    #[arg(long, default_value_t = 0.1)]
    delta: f32,
    /// Samples M in the interval.
    #[arg(long, default_value_t = 64)]
    samples: usize,
    /// Colour threshold t0 (mean absolute RGB difference in [0, 1]).
    #[arg(long, default_value_t = 0.02)]
    t0: f32,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON instead of a Markdown table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: VisibilityArgs) -> Result<()> {
    let path = &args.data;
    let scene = data::load(path, &data::LoadOptions::default())?;
    let frozen = load_prior(&args.prior, &scene)?;
    let check = surface::multiview::Check { delta: args.delta, samples: args.samples, t0: args.t0 };
    let spread = args.sources.into();
    let r = surface::multiview::evaluate_visibility(&scene, &frozen, &check, args.k, spread, args.points, args.seed)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{r}");
    }
    Ok(())
}
