//! `nerfprior inspect`: what a dataset holds, as the loader reads it.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// A dataset folder or file (transforms*.json, cameras.npz, COLMAP model, Neural RGB-D, 7-Scenes frames, ScanNet export, Replica, Record3D or Polycam export).
    path: PathBuf,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Integer image downscale factor (1 = full resolution).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    downscale: u32,
    /// Hold out every N-th frame for evaluation (0 = none) unless the dataset has a test split.
    #[arg(long, default_value_t = 8)]
    holdout_every: usize,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let InspectArgs { path, json, downscale, holdout_every } = args;
    let opts = data::LoadOptions { downscale, decode: false, holdout_every, ..Default::default() };
    let report = data::inspect::Inspection::of(&data::load(&path, &opts)?);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
