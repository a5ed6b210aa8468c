//! `nerfprior prior`: the NeRF prior trained on its own.

use super::{read_prior_config, PresetArg, StageData, Training};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PriorArgs {
    #[command(flatten)]
    stage: StageData,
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
    /// Steps between checkpoints (0: only the last).
    #[arg(long, default_value_t = 500)]
    checkpoint_every: usize,
}

pub fn run(args: PriorArgs) -> Result<()> {
    let StageData { data: path, downscale, seed } = args.stage;
    let scene = data::load(&path, &data::LoadOptions { downscale, ..Default::default() })?;
    super::check_heldout_size(&scene, downscale)?;
    let preset = args.preset.or_scene(&scene);
    let mut config = match &args.config {
        Some(f) => read_prior_config(f, preset)?,
        None => prior::config::PriorConfig::layered(preset.prior()),
    };
    if let Some(n) = args.training.iters {
        config.change("--iters", |c| c.iterations = n);
    }
    if let Some(b) = args.training.batch {
        config.change("--batch", |c| c.batch_rays = b);
    }
    let opts = prior::run::RunOptions {
        out: args.out.clone(),
        config,
        seed,
        resume: args.training.resume,
        checkpoint_every: args.checkpoint_every,
        renders: true,
        quiet: false,
    };
    let m = prior::run::run(&scene, &opts)?;
    println!("{}", serde_json::to_string_pretty(&m)?);
    println!("prior written to {}", args.out.join("prior.safetensors").display());
    Ok(())
}
