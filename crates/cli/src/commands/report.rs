//! `nerfprior report`: a run folder's report.html built again.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReportArgs {
    /// The run folder (the --out of reconstruct or demo).
    run: PathBuf,
    /// The dataset, to orient the 3D view with its cameras' up [default: +z up].
    #[arg(long)]
    scene: Option<PathBuf>,
}

pub fn run(args: ReportArgs) -> Result<()> {
    let up = match &args.scene {
        Some(p) => {
            Some(pipeline::camera_up(&data::load(p, &data::LoadOptions { decode: false, ..Default::default() })?))
        }
        None => None,
    };
    let run = &args.run;
    let title = format!("nerfprior: {}", run.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
    let page = report::write(run, &report::Options { up, title, ..Default::default() })?;
    println!("{}", page.display());
    Ok(())
}
