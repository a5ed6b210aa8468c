//! `nerfprior mesh`: marching cubes on a trained surface.

use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct MeshArgs {
    /// A surface run folder (holding model.safetensors).
    run: PathBuf,
    /// Grid points along the longest side of the scene box.
    #[arg(long, default_value_t = 512)]
    res: usize,
    /// Vertex colours from the colour field (seen along the inward normal).
    #[arg(long)]
    colors: bool,
    /// Drop connected pieces with fewer faces than this fraction of the largest (0 keeps all).
    #[arg(long, default_value_t = 0.0)]
    min_piece: f64,
    /// Keep only the faces inside this world-frame box: `XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX`.
    #[arg(long, value_parser = parse_box)]
    crop: Option<geom::Aabb>,
    /// Simplify to at most this many faces (quadric edge collapses: flat parts lose their
    /// triangles first, edges and borders stay; 0 keeps all).
    #[arg(long, default_value_t = 0)]
    max_faces: usize,
    /// Output mesh, its format by the extension: .ply, .obj or .glb [default: RUN/mesh_RES.ply].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX` as a box.
fn parse_box(text: &str) -> std::result::Result<geom::Aabb, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|w| w.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("{e}"))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{text}': six finite numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX are needed"));
    }
    if (0..3).any(|a| v[a] >= v[a + 3]) {
        return Err(format!("'{text}': each minimum must be below its maximum"));
    }
    Ok(geom::Aabb::new(glam::DVec3::new(v[0], v[1], v[2]), glam::DVec3::new(v[3], v[4], v[5])))
}

pub fn run(args: MeshArgs) -> Result<()> {
    let MeshArgs { run: dir, res, colors, min_piece, crop, max_faces, out } = args;
    let out = out.unwrap_or_else(|| dir.join(format!("mesh_{res}.ply")));
    geom::check_mesh_extension(&out)?;
    anyhow::ensure!(res >= 8, "--res {res}: the mesh needs at least 8 grid points along the box's longest side");
    anyhow::ensure!(
        (0.0..=1.0).contains(&min_piece),
        "--min-piece {min_piece}: a fraction of the largest piece's faces, in [0, 1]"
    );
    let budget = geom::MemoryBudget::get().map_err(anyhow::Error::msg)?;
    let model = dir.join("model.safetensors");
    let (field, norm) = surface::load_model(&model).with_context(|| format!("loading {}", model.display()))?;
    let t = std::time::Instant::now();
    if res > mesh::PILOT_RESOLUTION {
        // The output's size from a coarse extraction: triangles grow with res².
        let pilot = surface::extract_mesh(&field, &norm, mesh::PILOT_RESOLUTION, false)?.faces.len();
        let faces = mesh::faces_at(res, mesh::PILOT_RESOLUTION, pilot);
        budget
            .check(
                &format!(
                    "--res {res}: the mesh (about {faces} triangles, from {pilot} at --res {})",
                    mesh::PILOT_RESOLUTION
                ),
                mesh::output_bytes(faces),
            )
            .map_err(anyhow::Error::msg)?;
    }
    let mut m = surface::extract_mesh(&field, &norm, res, colors)?;
    if min_piece > 0.0 {
        let (clean, removed) = mesh::remove_small_components(&m, min_piece);
        println!("removed {removed} small pieces");
        m = clean;
    }
    anyhow::ensure!(
        !m.faces.is_empty(),
        "{}: the SDF has no zero crossing inside its box at --res {res}: no surface to write",
        model.display()
    );
    if let Some(b) = crop {
        m = m.cropped(&b);
        anyhow::ensure!(!m.faces.is_empty(), "--crop: no face of the mesh lies inside the box {b:?}");
    }
    if max_faces > 0 && m.faces.len() > max_faces {
        m = mesh::quadric::simplify(&m, max_faces);
    }
    geom::write_mesh(&out, &m)?;
    println!(
        "{} vertices, {} faces in {:.1} s -> {}",
        m.vertices.len(),
        m.faces.len(),
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
