//! `nerfprior ablate`: the rows of the paper's Table 5 at one budget.

use super::{read_surface_config, PresetArg};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct AblateArgs {
    /// The dataset.
    data: PathBuf,
    /// Output folder (prior/, rows/NAME/, ablation.json); finished rows are kept.
    #[arg(long)]
    out: PathBuf,
    /// Ground-truth mesh [default: DATA/mesh_gt.ply, as the built-in scenes write it].
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Surface iterations of every row [default: the preset's].
    #[arg(long)]
    budget: Option<usize>,
    /// Prior iterations [default: the preset's].
    #[arg(long)]
    prior_iters: Option<usize>,
    #[command(flatten)]
    preset: PresetArg,
    /// A surface configuration (TOML) to start every row from, instead of the preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Only these rows (comma-separated).
    #[arg(long, value_delimiter = ',')]
    rows: Vec<String>,
    /// Evaluation protocol.
    #[arg(long, default_value = "neural-rgbd")]
    protocol: String,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print {"rows": [...]} as JSON instead of Markdown.
    #[arg(long)]
    json: bool,
}

pub fn run(args: AblateArgs) -> Result<()> {
    let path = &args.data;
    let preset = args.preset.or_load(path, 1)?;
    let gt = args.gt.unwrap_or_else(|| path.join("mesh_gt.ply"));
    if !gt.is_file() {
        anyhow::bail!("{}: no ground-truth mesh (give one with --gt)", gt.display());
    }
    let mut surf = match &args.config {
        Some(p) => read_surface_config(p, preset)?.config,
        None => surface::SurfaceConfig::preset(preset.surface()),
    };
    if let Some(n) = args.budget {
        surf.iterations = n;
    }
    let mut prior_cfg = prior::config::PriorConfig::preset(preset.prior());
    if let Some(n) = args.prior_iters {
        prior_cfg.iterations = n;
    }
    let opts = pipeline::ablate::AblateOptions {
        out: args.out,
        prior: prior_cfg,
        surface: surf,
        gt,
        protocol: args.protocol.parse()?,
        downscale: 1,
        seed: args.seed,
        rows: args.rows,
        quiet: false,
    };
    let table = pipeline::ablate::ablate(path, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "rows": table }))?);
    } else {
        print!("{}", pipeline::ablate::markdown(&table));
    }
    Ok(())
}
