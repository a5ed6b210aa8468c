//! `nerfprior tsdf`: a dataset's metric depth fused into a mesh.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TsdfArgs {
    /// The dataset (any supported format with metric depth).
    data: PathBuf,
    /// Output PLY.
    #[arg(long)]
    out: PathBuf,
    /// Voxel edge (world units, metres for rooms).
    #[arg(long, default_value_t = 0.02, value_parser = super::positive)]
    voxel: f64,
    /// Truncation distance (world units) [default: 3 voxels].
    #[arg(long, value_parser = super::positive)]
    truncation: Option<f64>,
    /// Integer downscale factor of the depth maps.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    downscale: u32,
}

pub fn run(args: TsdfArgs) -> Result<()> {
    let TsdfArgs { data: path, out, voxel, truncation, downscale } = args;
    let scene = data::load(&path, &data::LoadOptions { downscale, holdout_every: 0, ..Default::default() })?;
    let opts = pipeline::tsdf::TsdfOptions { voxel, truncation: truncation.unwrap_or(3.0 * voxel) };
    let vol = pipeline::tsdf::fuse(&scene, &opts)?;
    let m = pipeline::tsdf::extract(&vol)?;
    if m.faces.is_empty() {
        anyhow::bail!("{}: the fused depth has no surface inside the scene bounds", path.display());
    }
    geom::ply::write(&out, &m)?;
    println!(
        "{}: {} vertices, {} faces from a {}×{}×{} volume ({:.1} % observed), voxel {voxel}, truncation {}",
        out.display(),
        m.vertices.len(),
        m.faces.len(),
        vol.dims[0],
        vol.dims[1],
        vol.dims[2],
        100.0 * vol.observed_fraction(),
        opts.truncation
    );
    Ok(())
}
