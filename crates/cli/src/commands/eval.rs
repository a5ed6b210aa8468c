//! `nerfprior eval`: a mesh scored against the ground truth under a named protocol.

use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct EvalArgs {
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
}

pub fn run(args: EvalArgs) -> Result<()> {
    // A string, not a fixed set: the protocol's parser also takes aliases and other spellings.
    let mut protocol: eval::Protocol = args.protocol.parse()?;
    if let (Some(n), eval::Protocol::NeuralRgbd(p)) = (args.min_views, &mut protocol) {
        p.min_views = n;
    }
    let (views, bounds) = match &args.scene {
        Some(path) => {
            let s = data::load(path, &data::LoadOptions { decode: false, holdout_every: 0, ..Default::default() })?;
            (s.frames.iter().map(|f| eval::View::new(f.intrinsics, f.pose)).collect(), Some(s.bounds))
        }
        None => (Vec::new(), None),
    };
    let metrics = eval::evaluate_files(&args.mesh, &args.gt, &views, bounds, &protocol, args.seed)?;
    let text = serde_json::to_string_pretty(&metrics)?;
    let out = args.out.unwrap_or_else(|| args.mesh.with_extension("eval.json"));
    geom::write_atomic(&out, text.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    if args.json {
        println!("{text}");
    } else {
        println!("{metrics}");
        println!("metrics written to {}", out.display());
    }
    Ok(())
}
