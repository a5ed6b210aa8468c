//! `nerfprior bench`: benchmarks, each figure beside a reference measured in the same run.

use anyhow::Result;

#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(clap::Subcommand)]
enum BenchWhat {
    /// Engine hot paths: SDF field, NeuS MLP, TensoRF lookup, dense layers vs plain gemm, hash grid vs pure gather.
    Engine {
        /// Measure only this many threads [default: 1 and 2].
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON object {"results": [...]}.
        #[arg(long)]
        json: bool,
        /// Batch size factor (1.0 = the documented sizes; smaller for a quick look).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
    },
}

/// The most threads a measurement starts (more than any machine it is meant for).
const MAX_THREADS: usize = 1024;
/// Peak memory of `bench engine` besides its batches, and per unit of `--scale` (measured
/// with one thread: 97 MB at 0.05, 218 MB at 0.2; rounded up).
const BASE_BYTES: u64 = 64 << 20;
const BYTES_PER_SCALE: u64 = 1 << 30;

pub fn run(args: BenchArgs) -> Result<()> {
    let BenchWhat::Engine { threads, json, scale } = args.what;
    if let Some(t) = threads {
        anyhow::ensure!(
            (1..=MAX_THREADS).contains(&t),
            "--threads {t}: a measurement takes 1 to {MAX_THREADS} threads"
        );
    }
    anyhow::ensure!(
        scale.is_finite() && scale > 0.0,
        "--scale {scale}: the batch size factor must be a positive number (1.0 = the documented sizes)"
    );
    let needed = BASE_BYTES as f64 + scale * BYTES_PER_SCALE as f64;
    geom::MemoryBudget::get()
        .and_then(|b| b.check(&format!("--scale {scale}"), (needed < u64::MAX as f64).then_some(needed as u64)))
        .map_err(anyhow::Error::msg)?;
    let counts = match threads {
        Some(t) => vec![t],
        None => vec![1, 2],
    };
    let mut results = Vec::new();
    for t in counts {
        let r = engine::bench::run(t, scale);
        if !json {
            print!("{r}");
        }
        results.push(r);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&engine::bench::BenchReport { results })?);
    }
    Ok(())
}
