//! `nerfprior surface`: the SDF trained on its own, with or without a prior.

use super::{read_surface_config, PresetArg, StageData, Training};
use anyhow::Result;
use clap::ValueEnum;
use std::path::PathBuf;

/// `--field`: [`surface::FieldKind`] by name.
#[derive(Clone, Copy, ValueEnum)]
pub enum Field {
    Grid,
    NeusMlp,
}

impl From<Field> for surface::FieldKind {
    fn from(f: Field) -> Self {
        match f {
            Field::Grid => surface::FieldKind::Grid,
            Field::NeusMlp => surface::FieldKind::NeusMlp,
        }
    }
}

#[derive(clap::Args)]
pub struct SurfaceArgs {
    #[command(flatten)]
    stage: StageData,
    /// A prior run folder (from `nerfprior prior`); without it the prior terms are off.
    #[arg(long)]
    prior: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    preset: PresetArg,
    /// A configuration file (TOML): the keys that differ from its `base` preset, or from the preset (configs/ has examples; a run's config.toml lists every key).
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    training: Training,
    /// SDF network: grid (hash grid + small MLP) or neus-mlp (the paper's 8×256 MLP, much slower on CPU) [default: the config's, grid].
    #[arg(long, value_enum)]
    field: Option<Field>,
    /// Steps between checkpoints (0: only the last).
    #[arg(long, default_value_t = 250)]
    checkpoint_every: usize,
}

pub fn run(args: SurfaceArgs) -> Result<()> {
    let StageData { data: path, downscale, seed } = args.stage;
    let scene = data::load(&path, &data::LoadOptions { downscale, ..Default::default() })?;
    let preset = args.preset.or_scene(&scene);
    let mut config = match &args.config {
        Some(f) => read_surface_config(f, preset)?,
        None => surface::SurfaceConfig::layered(preset.surface()),
    };
    if let Some(n) = args.training.iters {
        config.change("--iters", |c| c.iterations = n);
    }
    if let Some(f) = args.field {
        config.change("--field", |c| c.field = f.into());
    }
    if let Some(b) = args.training.batch {
        config.change("--batch", |c| c.batch_rays = b);
    }
    let prior = match &args.prior {
        Some(d) => Some(super::load_prior(d, &scene)?),
        None => None,
    };
    let opts = surface::RunOptions {
        out: args.out.clone(),
        config,
        seed,
        resume: args.training.resume,
        checkpoint_every: args.checkpoint_every,
        renders: true,
        quiet: false,
    };
    let m = surface::run(&scene, prior.as_ref(), &opts)?;
    println!("{}", serde_json::to_string_pretty(&m)?);
    println!("mesh written to {}", args.out.join("mesh.ply").display());
    Ok(())
}
