//! `nerfprior demo`: the built-in room generated and reconstructed end to end.

use super::Quality;
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder (scene/, prior/, surface/, metrics.json, report.html).
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// fast (≈ 10–14 min on 2 cores), balanced (2× surface iterations) or best (4×).
    #[arg(long, value_enum, default_value_t = Quality::Fast)]
    quality: Quality,
}

pub fn run(args: DemoArgs) -> Result<()> {
    let DemoArgs { out, quality } = args;
    let scene_dir = out.join("scene");
    let t = std::time::Instant::now();
    if !scene_dir.join("transforms.json").exists() {
        let summary = synth::write(&synth::generate(&synth::SynthConfig::room()), &scene_dir)
            .with_context(|| format!("writing the scene to {}", scene_dir.display()))?;
        println!("{summary}");
        println!("generated in {:.1} s\n", t.elapsed().as_secs_f64());
    }
    let mut opts = pipeline::Options {
        out: out.clone(),
        prior: prior::config::PriorConfig::layered(prior::config::Preset::Indoor),
        surface: surface::SurfaceConfig::layered(surface::Preset::Indoor),
        gt: Some(scene_dir.join("mesh_gt.ply")),
        eval_bounds: None,
        protocol: "neural-rgbd".parse()?,
        downscale: 1,
        seed: 0,
        quiet: false,
        adapt: pipeline::Adapt::AUTO,
    };
    let quality = pipeline::Quality::from(quality);
    quality.apply_prior(&mut opts.prior);
    quality.apply_surface(&mut opts.surface);
    let report = pipeline::reconstruct(&scene_dir, &opts)?;
    println!("{report}");
    println!("total {:.0} s; figures in {}", t.elapsed().as_secs_f64(), out.join("metrics.json").display());
    Ok(())
}
