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

pub fn run(args: BenchArgs) -> Result<()> {
    let BenchWhat::Engine { threads, json, scale } = args.what;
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
