//! `nerfprior view`: a mesh pictured from a dataset's cameras.

use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ViewArgs {
    /// The mesh (PLY or OBJ, world frame of the dataset).
    mesh: PathBuf,
    /// The dataset whose cameras to use.
    #[arg(long)]
    scene: PathBuf,
    /// Frame indices (comma-separated) [default: the held-out views].
    #[arg(long, value_delimiter = ',')]
    frames: Vec<usize>,
    /// Shade with the mesh's vertex colours instead of its normals.
    #[arg(long)]
    colors: bool,
    /// Colour the mesh by its signed distance to this ground-truth mesh (world frame):
    /// white on it, red in front of it (the side its normals face), blue behind.
    #[arg(long, conflicts_with = "colors")]
    error_to: Option<PathBuf>,
    /// Distance (world units, metres for rooms) at which --error-to's colours saturate.
    #[arg(long, default_value_t = 0.05, requires = "error_to")]
    error_scale: f64,
    /// Output folder for NAME_mesh.png files.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: ViewArgs) -> Result<()> {
    let ViewArgs { mesh: mesh_path, scene: scene_path, frames, colors, error_to, error_scale, out } = args;
    let mut m = read_drawable(&mesh_path, "to picture")?;
    anyhow::ensure!(
        error_scale.is_finite() && error_scale > 0.0,
        "--error-scale must be a positive distance (got {error_scale})"
    );
    if let Some(gt_path) = &error_to {
        let gt = read_drawable(gt_path, "to measure against")?;
        m.colors = Some(eval::view::error_colors(&m, &gt, error_scale, eval::view::error_density(error_scale)));
        println!(
            "coloured by the distance to {}: white on it, red in front, blue behind, saturated at {error_scale}",
            gt_path.display()
        );
    }
    let scene = data::load(&scene_path, &data::LoadOptions { decode: false, ..Default::default() })?;
    let frames = if frames.is_empty() { scene.heldout.clone() } else { frames };
    // Every frame asked for exists before the first picture is written.
    if let Some(i) = frames.iter().find(|&&i| i >= scene.frames.len()) {
        anyhow::bail!("--frames: frame {i}: the scene has {} frames", scene.frames.len());
    }
    let bvh = geom::Bvh::build(&m);
    geom::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let shading = if colors || error_to.is_some() { eval::view::Shading::Colors } else { eval::view::Shading::Normals };
    for i in frames {
        let f = &scene.frames[i];
        let p = out.join(format!("{}_mesh.png", f.name));
        pipeline::write_mesh_view(&m, &bvh, f, shading, &p)?;
        println!("{}", p.display());
    }
    Ok(())
}

/// A mesh file with something to draw: triangles, every vertex finite and of a sensible
/// size ([`geom::TriMesh::validate`]); an empty, face-less, NaN or 1e30 mesh would picture
/// as blank images.
fn read_drawable(path: &std::path::Path, what: &str) -> Result<geom::TriMesh> {
    let m = geom::read_mesh(path)?;
    m.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    anyhow::ensure!(!m.faces.is_empty(), "{}: the mesh has no faces {what}", path.display());
    Ok(m)
}
