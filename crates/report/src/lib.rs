//! `report.html`: one self-contained page a person can look at after a run.
//!
//! It shows the metrics table, the training curves of both stages (inline SVG), held-out
//! views (ground truth beside the prior's and the surface's renders, depth, opacity and
//! the mesh's normals), the resolved configurations, and the mesh in an interactive 3D
//! view drawn by a small WebGL 2 viewer of our own ([`VIEWER_JS`]). Everything is embedded
//! (images as PNG data URIs; the mesh, reduced by vertex clustering to a face budget, as
//! a base64 binary glTF, the format `--export X.glb` writes, which the viewer parses and
//! offers for download), so the page works offline and nothing is fetched when it is
//! opened.
//!
//! The page reads the pipeline's run folder (`metrics.json`, `prior/`, `surface/`) and
//! tolerates missing parts: a stage that has not run yet is simply absent from the page.

mod base64;
pub mod html;
pub mod plot;

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The viewer's script, embedded in every page.
pub const VIEWER_JS: &str = include_str!("viewer.js");
const STYLE: &str = include_str!("style.css");

/// What goes into the page.
#[derive(Debug, Clone)]
pub struct Options {
    /// Faces of the mesh in the 3D view at most (the full mesh stays in `mesh.ply`).
    pub max_faces: usize,
    /// Held-out views shown at most (evenly spread over those rendered).
    pub max_views: usize,
    /// World "up" for the 3D view's orbit (e.g. from the cameras); `None`: +z.
    pub up: Option<[f64; 3]>,
    /// Page title.
    pub title: String,
}

impl Default for Options {
    fn default() -> Self {
        Options { max_faces: 150_000, max_views: 4, up: None, title: "nerfprior run".into() }
    }
}

fn read_json(path: &Path) -> Result<Option<serde_json::Value>> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Some(serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", path.display()))?))
}

/// The JSON lines of a training log; lines that do not parse (a log cut by a kill) are skipped.
fn read_log(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .map(|t| t.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
        .unwrap_or_default()
}

fn series(log: &[serde_json::Value], key: &str, name: &str) -> plot::Series {
    plot::Series {
        name: name.into(),
        points: log.iter().filter_map(|r| Some((r.get("step")?.as_f64()?, r.get(key)?.as_f64()?))).collect(),
    }
}

/// The surface's optional terms (log key, legend), charted only where the run used them.
const OPTIONAL_SURFACE_TERMS: [(&str, &str); 8] = [
    ("depth", "depth consistency"),
    ("sweep_points", "sweep points"),
    ("sensor_depth", "sensor depth"),
    ("camera_free_space", "camera free space"),
    ("curvature", "curvature"),
    ("manhattan", "Manhattan"),
    ("mono_depth", "mono depth"),
    ("mono_normal", "mono normals"),
];

/// The loss terms of the surface's chart: the total and the four terms every run has,
/// then each optional term with a positive value somewhere in the log.
fn surface_term_series(log: &[serde_json::Value]) -> Vec<plot::Series> {
    let always = [
        ("loss", "total"),
        ("rgb", "colour L1"),
        ("sigma", "prior σ"),
        ("color", "prior colour"),
        ("eikonal", "eikonal"),
    ];
    let used = OPTIONAL_SURFACE_TERMS
        .into_iter()
        .filter(|(key, _)| log.iter().any(|r| r.get(*key).and_then(|v| v.as_f64()).is_some_and(|v| v > 0.0)));
    always.into_iter().chain(used).map(|(key, name)| series(log, key, name)).collect()
}

/// Frame indices with a file `NNNN<suffix>` in `dir`.
fn rendered_frames(dir: &Path, suffix: &str) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix(suffix)).map(str::to_string))
                .filter(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

fn pick_evenly<T: Clone>(all: &[T], n: usize) -> Vec<T> {
    if all.len() <= n {
        return all.to_vec();
    }
    (0..n).map(|i| all[i * (all.len() - 1) / (n - 1).max(1)].clone()).collect()
}

fn png_uri(path: &Path) -> Option<String> {
    let bytes = std::fs::read(path).ok()?;
    Some(format!("data:image/png;base64,{}", base64::encode(&bytes)))
}

/// The mesh for the viewer: a binary glTF (`.glb`, as `mesh --out X.glb` and
/// `reconstruct --export X.glb` write it) of the mesh reduced to the face budget, base64,
/// with its counts and the scene's up axis; `{}` when there is no mesh.
fn mesh_payload(path: &Path, opts: &Options) -> Result<(serde_json::Value, Option<(usize, usize)>)> {
    if !path.exists() {
        return Ok((serde_json::json!({}), None));
    }
    let full = geom::ply::read(path).with_context(|| format!("reading {}", path.display()))?;
    if full.faces.is_empty() {
        return Ok((serde_json::json!({}), None));
    }
    let m = mesh::simplify::to_face_budget(&full, opts.max_faces);
    let up = opts.up.unwrap_or([0.0, 0.0, 1.0]);
    let payload = serde_json::json!({
        "vertices": m.vertices.len(),
        "faces": m.faces.len(),
        "full_faces": full.faces.len(),
        "has_colors": m.colors.is_some(),
        "up": up,
        "glb": base64::encode(&geom::glb::to_bytes(&m)),
    });
    Ok((payload, Some((m.faces.len(), full.faces.len()))))
}

/// Builds `RUN/report.html` from the run folder `run` (written atomically); returns its path.
pub fn write(run: &Path, opts: &Options) -> Result<PathBuf> {
    if !run.is_dir() {
        anyhow::bail!("{}: not a run folder", run.display());
    }
    // A run has begun once a stage has written its configuration; any other folder (a
    // dataset, a home folder) is not given a report.html.
    let begun = ["prior", "surface"]
        .iter()
        .any(|stage| ["config.toml", "metrics.json"].iter().any(|f| run.join(stage).join(f).is_file()));
    if !begun {
        anyhow::bail!(
            "{}: not a run folder: it holds neither prior/ nor surface/ with a config.toml or metrics.json \
             (the --out of reconstruct or demo)",
            run.display()
        );
    }
    let prior_dir = run.join("prior");
    let surf_dir = run.join("surface");
    let metrics = match read_json(&run.join("metrics.json"))? {
        Some(m) => m,
        None => serde_json::json!({
            "prior": read_json(&prior_dir.join("metrics.json"))?,
            "surface": read_json(&surf_dir.join("metrics.json"))?,
            "evaluation": read_json(&surf_dir.join("mesh.eval.json"))?,
        }),
    };
    let mut page = html::Page::new(&opts.title, STYLE);
    page.failures(&metrics);
    page.headline(&metrics);
    let (mesh, counts) = mesh_payload(&surf_dir.join("mesh.ply"), opts)?;
    page.viewer(&mesh, counts, VIEWER_JS);
    page.metrics(&metrics);

    let plog = read_log(&prior_dir.join("log.jsonl"));
    let slog = read_log(&surf_dir.join("log.jsonl"));
    let charts = [
        plot::chart("Prior: training PSNR", "dB", &[series(&plog, "psnr", "PSNR")], false),
        plot::chart(
            "Prior: loss",
            "loss",
            &[series(&plog, "loss", "total"), series(&plog, "l1", "L1"), series(&plog, "free_space", "free space")],
            true,
        ),
        plot::chart("Surface: loss terms", "loss", &surface_term_series(&slog), true),
        plot::chart("Surface: training PSNR", "dB", &[series(&slog, "psnr", "PSNR")], false),
        plot::chart("Surface: inverse deviation s", "s", &[series(&slog, "s", "s")], true),
    ];
    page.charts(&charts);

    let prior_renders = prior_dir.join("renders");
    let surf_renders = surf_dir.join("renders");
    let mut frames = rendered_frames(&prior_renders, "_gt.png");
    if frames.is_empty() {
        frames = rendered_frames(&surf_renders, "_rgb.png");
    }
    let rows: Vec<(String, Vec<(String, Option<String>)>)> = pick_evenly(&frames, opts.max_views)
        .into_iter()
        .map(|f| {
            let cells = [
                ("ground truth", prior_renders.join(format!("{f}_gt.png"))),
                ("prior", prior_renders.join(format!("{f}_rgb.png"))),
                ("prior depth", prior_renders.join(format!("{f}_depth.png"))),
                ("prior opacity", prior_renders.join(format!("{f}_opacity.png"))),
                ("surface", surf_renders.join(format!("{f}_rgb.png"))),
                ("surface depth", surf_renders.join(format!("{f}_depth.png"))),
                ("mesh normals", surf_renders.join(format!("{f}_normals.png"))),
                (
                    "mesh error (white on the truth, red in front, blue behind)",
                    surf_renders.join(format!("{f}_error.png")),
                ),
            ];
            (f, cells.into_iter().map(|(name, p)| (name.to_string(), png_uri(&p))).collect())
        })
        .collect();
    page.views(&rows);

    let configs: Vec<(String, String)> =
        [("prior", prior_dir.join("config.toml")), ("surface", surf_dir.join("config.toml"))]
            .into_iter()
            .filter_map(|(n, p)| std::fs::read_to_string(p).ok().map(|t| (n.to_string(), t)))
            .collect();
    page.configs(&configs);

    let out = run.join("report.html");
    geom::write_atomic(&out, page.finish().as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_chart_shows_the_optional_terms_a_run_used() {
        let log: Vec<serde_json::Value> = (1..=3)
            .map(|step| {
                serde_json::json!({
                    "step": step, "loss": 0.5, "rgb": 0.1, "sigma": 0.01, "color": 0.02, "eikonal": 0.03,
                    "depth": if step == 3 { 0.004 } else { 0.0 }, "sweep_points": 0.0, "mono_depth": 0.0,
                })
            })
            .collect();
        let names: Vec<String> = surface_term_series(&log).into_iter().map(|s| s.name).collect();
        assert_eq!(names, ["total", "colour L1", "prior σ", "prior colour", "eikonal", "depth consistency"]);
    }
}
