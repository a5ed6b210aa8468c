//! `nerfprior ablate`: the rows of the paper's Table 5 at one budget, each a surface run
//! in `OUT/rows/NAME` (finished rows are kept), scored against a ground-truth mesh.
//!
//! | row | prior terms | multi-view | depth | eikonal |
//! |---|---|---|---|---|
//! | `base` | – | – | – | ✓ |
//! | `base+mv+depth` | – | ✓ (projection-colour check: no prior) | ✓ (sgn_σ = 1) | ✓ |
//! | `prior` | the prior's own density, meshed at alpha ½ of its step | | | |
//! | `base+prior` | ✓ | – | – | ✓ |
//! | `base+prior+mv` | ✓ | ✓ | – | ✓ |
//! | `full-no-eikonal` | ✓ | ✓ | ✓ | – |
//! | `full` | ✓ | ✓ | ✓ | ✓ |
//!
//! The multi-view and depth settings (visibility method, thresholds, start fractions) are
//! those of the surface configuration given; only their `enabled` flags change per row.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The row names, in the table's order.
pub const ROWS: [&str; 7] =
    ["base", "base+mv+depth", "prior", "base+prior", "base+prior+mv", "full-no-eikonal", "full"];

#[derive(Debug, Clone)]
pub struct AblateOptions {
    pub out: PathBuf,
    pub prior: prior::config::PriorConfig,
    /// The surface configuration every row starts from (with the budget applied).
    pub surface: surface::SurfaceConfig,
    pub gt: PathBuf,
    pub protocol: eval::Protocol,
    pub downscale: u32,
    pub seed: u64,
    /// Rows to run (all when empty).
    pub rows: Vec<String>,
    pub quiet: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub row: String,
    /// `None` when the row produced an empty mesh (its F-scores are then 0).
    pub chamfer: Option<f64>,
    pub normal_consistency: Option<f64>,
    pub fscore: f64,
    pub fscore_2cm: Option<f64>,
    pub objects_fscore: Option<f64>,
    /// Surface training time (s); 0 for the prior row.
    pub train_seconds: f64,
}

/// The surface configuration of a row (`None` for the prior row), and whether the row
/// uses the prior.
pub fn row_config(row: &str, base: &surface::SurfaceConfig) -> Result<Option<(surface::SurfaceConfig, bool)>> {
    let mut c = base.clone();
    let (p, mv, d, eik) = match row {
        "base" => (false, false, false, true),
        "base+mv+depth" => (false, true, true, true),
        "prior" => return Ok(None),
        "base+prior" => (true, false, false, true),
        "base+prior+mv" => (true, true, false, true),
        "full-no-eikonal" => (true, true, true, false),
        "full" => (true, true, true, true),
        other => anyhow::bail!("unknown ablation row '{other}' (rows: {})", ROWS.join(", ")),
    };
    c.multiview.enabled = mv;
    c.depth.enabled = d;
    if !eik {
        c.lambda_eikonal = 0.0;
    }
    Ok(Some((c, p)))
}

/// The prior's own surface: marching cubes of alpha(x) at the prior's step, at level ½,
/// over the scene box, in the world frame.
pub fn prior_mesh(frozen: &prior::Prior, scene: &data::Scene, res: usize) -> Result<geom::TriMesh> {
    let b = scene.normalization.box_to_normalized(&scene.bounds);
    let grid = mesh::Grid::over(b.min.to_array(), b.max.to_array(), res);
    let mut m = mesh::extract(&grid, mesh::Options::default(), |p, v| {
        let flat: Vec<f32> = p.iter().flatten().copied().collect();
        // Free space positive, as for the SDF: normals point out of the occupied region.
        for (o, a) in v.iter_mut().zip(frozen.alpha(&flat, frozen.step)) {
            *o = 0.5 - a;
        }
    })?;
    for v in m.vertices.iter_mut() {
        let w = scene.normalization.to_world(glam::DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64));
        *v = [w.x as f32, w.y as f32, w.z as f32];
    }
    Ok(m)
}

/// Runs (or resumes) the table's rows; writes `OUT/ablation.json`.
pub fn ablate(data: &Path, opts: &AblateOptions) -> Result<Vec<Row>> {
    let scene = data::load(data, &data::LoadOptions { downscale: opts.downscale, ..Default::default() })?;
    geom::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let rows: Vec<String> =
        if opts.rows.is_empty() { ROWS.iter().map(|s| s.to_string()).collect() } else { opts.rows.clone() };
    for r in &rows {
        row_config(r, &opts.surface)?;
    }
    let frozen = crate::finished_prior(
        &scene,
        &opts.out.join("prior"),
        &opts.prior.clone().into(),
        opts.seed,
        false,
        opts.quiet,
    )?;
    let mut out = Vec::new();
    for name in &rows {
        let dir = opts.out.join("rows").join(name.replace('+', "_"));
        let (mesh, secs) = match row_config(name, &opts.surface)? {
            None => {
                let p = dir.join("mesh.ply");
                if !p.exists() {
                    geom::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                    let m = prior_mesh(&frozen, &scene, opts.surface.mesh_resolution)?;
                    geom::ply::write(&p, &m).with_context(|| format!("writing {}", p.display()))?;
                }
                (p, 0.0)
            }
            Some((cfg, with_prior)) => {
                if !opts.quiet {
                    eprintln!("ablation row {name}");
                }
                crate::finished_surface(
                    &scene,
                    with_prior.then_some(&frozen),
                    &dir,
                    &cfg.into(),
                    opts.seed,
                    false,
                    opts.quiet,
                )?;
                let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json"))?)?;
                (dir.join("mesh.ply"), m["train_seconds"].as_f64().unwrap_or(0.0))
            }
        };
        let empty = geom::read_mesh(&mesh)?.faces.is_empty();
        if empty {
            if !opts.quiet {
                eprintln!("ablation row {name}: the mesh is empty (scored F = 0)");
            }
            out.push(Row {
                row: name.clone(),
                chamfer: None,
                normal_consistency: None,
                fscore: 0.0,
                fscore_2cm: Some(0.0),
                objects_fscore: Some(0.0),
                train_seconds: secs,
            });
            continue;
        }
        let e = crate::score_mesh(&mesh, &opts.gt, &scene, None, &opts.protocol, opts.seed)?;
        let v = serde_json::to_value(&e)?;
        let f = |k: &str| v.get(k).and_then(|x| x.as_f64());
        out.push(Row {
            row: name.clone(),
            chamfer: f("chamfer"),
            normal_consistency: f("normal_consistency"),
            fscore: f("fscore").unwrap_or(0.0),
            fscore_2cm: f("fscore_2cm"),
            objects_fscore: f("objects_fscore"),
            train_seconds: secs,
        });
    }
    let p = opts.out.join("ablation.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({ "rows": out }))?;
    geom::write_atomic(&p, json.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    Ok(out)
}

/// The table as Markdown.
pub fn markdown(rows: &[Row]) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "–".into());
    let mut s = String::from(
        "| row | CD | NC | F @ 5 cm | F @ 2 cm | objects F | surface training |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {:.3} | {} | {} | {:.0} s |\n",
            r.row,
            r.chamfer.map(|x| format!("{x:.4}")).unwrap_or_else(|| "– (empty)".into()),
            opt(r.normal_consistency),
            r.fscore,
            opt(r.fscore_2cm),
            opt(r.objects_fscore),
            r.train_seconds
        );
    }
    s
}
