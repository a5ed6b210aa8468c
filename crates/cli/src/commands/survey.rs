//! `nerfprior survey`: what a trained prior says of the scene along training rays.

use super::load_prior;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SurveyArgs {
    /// The dataset the prior was trained on.
    data: PathBuf,
    /// The prior's run folder (or its prior.safetensors).
    #[arg(long)]
    prior: PathBuf,
    /// Training rays to ask.
    #[arg(long, default_value_t = 4096)]
    rays: usize,
    /// Image downscale factor the prior was trained at.
    #[arg(long, default_value_t = 1)]
    downscale: u32,
    /// Random seed of the rays (reconstruct surveys with its own --seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: SurveyArgs) -> Result<()> {
    if args.rays == 0 {
        anyhow::bail!("--rays must be at least 1");
    }
    geom::MemoryBudget::get()
        .and_then(|b| b.check(&format!("--rays {}", args.rays), prior::survey::bytes_for_rays(args.rays)))
        .map_err(anyhow::Error::msg)?;
    let path = &args.data;
    let scene =
        data::load(path, &data::LoadOptions { decode: false, downscale: args.downscale, ..Default::default() })?;
    let frozen = load_prior(&args.prior, &scene)?;
    let s = prior::survey::survey(&frozen, &scene, args.rays, args.seed)
        .ok_or_else(|| anyhow::anyhow!("{}: no training views to survey", path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        let yes = |b: bool| if b { "yes" } else { "no" };
        println!("{s}");
        println!(
            "fills the view: {}; runs to the box's far faces: {}; sharp: {}",
            yes(s.fills_view()),
            yes(s.runs_to_faces()),
            yes(s.sharp())
        );
    }
    Ok(())
}
