//! A benchmark over a suite of scenes: [`reconstruct`](crate::reconstruct) on each one
//! exactly as a user's `nerfprior reconstruct DATA --gt MESH` would run it (the preset for
//! the scene's kind, the survey's adaptations, the `neural-rgbd` protocol), then the
//! figures per scene and in aggregate, mean and worst.
//!
//! Each scene's run goes to `OUT/NAME/`; its result is kept in `OUT/NAME/bench.json`, so
//! a benchmark stopped halfway resumes with the scenes it had not finished.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One scene to run.
#[derive(Debug, Clone)]
pub struct SuiteScene {
    pub name: String,
    /// The dataset the pipeline trains on.
    pub data: PathBuf,
    /// Its ground-truth mesh (world frame).
    pub gt: PathBuf,
    /// The region it is scored in (world frame), the same for each of its layouts; the
    /// loaded scene's bounds when `None`.
    pub eval_bounds: Option<geom::Aabb>,
}

/// How every scene is run.
#[derive(Debug, Clone)]
pub struct SuiteOptions {
    pub out: PathBuf,
    pub quality: crate::Quality,
    /// Iteration counts and mesh resolution in place of the presets' (small suites).
    pub prior_iters: Option<usize>,
    pub surface_iters: Option<usize>,
    pub mesh_res: Option<usize>,
    /// Configuration overlays (a name for messages, the TOML text of the keys to change)
    /// applied to every scene's prior and surface on top of its kind's preset.
    pub prior_overlay: Option<(String, String)>,
    pub surface_overlay: Option<(String, String)>,
    pub seed: u64,
    pub quiet: bool,
}

/// One scene's result: its name, its status and its figures.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SceneResult {
    pub name: String,
    /// "ok", or "failed: " and why.
    pub status: String,
    #[serde(flatten)]
    pub figures: Figures,
}

/// The figures of a scene, or their mean or worst over the suite (F-scores as fractions,
/// distances in the scene's units, `None` where there is none).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Figures {
    pub fscore: Option<f64>,
    pub fscore_2cm: Option<f64>,
    pub objects_fscore: Option<f64>,
    pub structure_rms: Option<f64>,
    /// Share of the walls, floor and ceiling farther than 5 cm from the mesh.
    pub structure_holes: Option<f64>,
    pub normal_consistency: Option<f64>,
    pub heldout_psnr: Option<f64>,
    pub seconds: Option<f64>,
}

/// The benchmark's result: `{"scenes": [...], "mean": {...}, "worst": {...}}`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SuiteReport {
    pub scenes: Vec<SceneResult>,
    pub mean: Figures,
    pub worst: Figures,
}

impl SceneResult {
    fn failed(name: &str, why: &anyhow::Error, seconds: f64) -> Self {
        SceneResult {
            name: name.to_string(),
            status: format!("failed: {why:#}"),
            figures: Figures { seconds: Some(seconds), ..Figures::default() },
        }
    }

    fn ok(&self) -> bool {
        self.status == "ok"
    }
}

/// The two stages' configurations of a scene of `kind`: the presets of its kind, scaled by
/// the quality, the overlays, then the suite's counts.
fn stage_configs(
    kind: data::SceneKind,
    opts: &SuiteOptions,
) -> Result<(stage::Layered<prior::config::PriorConfig>, stage::Layered<surface::SurfaceConfig>)> {
    let (prior_preset, surface_preset) = match kind {
        data::SceneKind::Indoor => (prior::config::Preset::Indoor, surface::Preset::Indoor),
        data::SceneKind::Object => (prior::config::Preset::Object, surface::Preset::Object),
    };
    let mut prior = prior::config::PriorConfig::layered(prior_preset);
    let mut surface = surface::SurfaceConfig::layered(surface_preset);
    opts.quality.apply_prior(&mut prior);
    opts.quality.apply_surface(&mut surface);
    if let Some((name, text)) = &opts.prior_overlay {
        prior.overlay(name, text).map_err(anyhow::Error::msg)?;
    }
    if let Some((name, text)) = &opts.surface_overlay {
        surface.overlay(name, text).map_err(anyhow::Error::msg)?;
    }
    if let Some(n) = opts.prior_iters {
        prior.change("--prior-iters", |c| c.iterations = n);
    }
    if let Some(n) = opts.surface_iters {
        surface.change("--surface-iters", |c| c.iterations = n);
    }
    if let Some(n) = opts.mesh_res {
        surface.change("--mesh-res", |c| c.mesh_resolution = n);
    }
    Ok((prior, surface))
}

/// Checks that every kind of scene gets valid configurations from `opts` (its overlays
/// apply to both kinds' presets), before any scene is generated or run.
pub fn check(opts: &SuiteOptions) -> Result<()> {
    let named = |overlay: &Option<(String, String)>, stage: &str| match overlay {
        Some((name, _)) => name.clone(),
        None => format!("the suite's {stage} configuration"),
    };
    for kind in [data::SceneKind::Indoor, data::SceneKind::Object] {
        let (prior, surface) = stage_configs(kind, opts)?;
        prior.config.validate().map_err(|e| anyhow::anyhow!("{}: {e}", named(&opts.prior_overlay, "prior")))?;
        surface.config.validate().map_err(|e| anyhow::anyhow!("{}: {e}", named(&opts.surface_overlay, "surface")))?;
    }
    Ok(())
}

/// The pipeline's options for one scene: [`stage_configs`] of its kind, its folder and
/// ground truth.
fn scene_options(scene: &SuiteScene, kind: data::SceneKind, opts: &SuiteOptions) -> Result<crate::Options> {
    let (prior, surface) = stage_configs(kind, opts)?;
    Ok(crate::Options {
        out: opts.out.join(&scene.name),
        prior,
        surface,
        gt: Some(scene.gt.clone()),
        eval_bounds: scene.eval_bounds,
        protocol: "neural-rgbd".parse()?,
        downscale: 1,
        seed: opts.seed,
        quiet: opts.quiet,
        adapt: crate::Adapt::AUTO,
    })
}

/// Runs one scene; a failed stage is a result, not an error.
fn run_scene(scene: &SuiteScene, opts: &SuiteOptions) -> SceneResult {
    let t = std::time::Instant::now();
    let run = || -> Result<crate::Report> {
        let info = data::load(&scene.data, &data::LoadOptions { decode: false, ..Default::default() })?;
        let o = scene_options(scene, info.kind, opts)?;
        crate::reconstruct(&scene.data, &o)
    };
    let report = match run() {
        Ok(r) => r,
        Err(e) => return SceneResult::failed(&scene.name, &e, t.elapsed().as_secs_f64()),
    };
    let ev = report.evaluation.unwrap_or_default();
    let num = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64());
    SceneResult {
        name: scene.name.clone(),
        status: "ok".into(),
        figures: Figures {
            fscore: num(&ev, "fscore"),
            fscore_2cm: num(&ev, "fscore_2cm"),
            objects_fscore: num(&ev, "objects_fscore"),
            structure_rms: num(&ev, "structure_rms"),
            structure_holes: num(&ev, "structure_holes"),
            normal_consistency: num(&ev, "normal_consistency"),
            heldout_psnr: num(&report.surface, "heldout_psnr"),
            seconds: Some(t.elapsed().as_secs_f64()),
        },
    }
}

/// Runs the suite (resuming: a scene whose `bench.json` exists is read, not run again).
pub fn run(scenes: &[SuiteScene], opts: &SuiteOptions) -> Result<SuiteReport> {
    anyhow::ensure!(!scenes.is_empty(), "the suite has no scenes");
    geom::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let mut results = Vec::with_capacity(scenes.len());
    for (i, scene) in scenes.iter().enumerate() {
        let stored = opts.out.join(&scene.name).join("bench.json");
        if let Some(r) = read_result(&stored) {
            results.push(r);
            continue;
        }
        if !opts.quiet {
            eprintln!("suite: scene {} of {}: {} ({})", i + 1, scenes.len(), scene.name, scene.data.display());
        }
        let t = std::time::Instant::now();
        let r = run_scene(scene, opts);
        if !opts.quiet {
            eprintln!("suite: {}: {} in {:.0} s", scene.name, r.status, t.elapsed().as_secs_f64());
        }
        geom::create_dir_all(stored.parent().unwrap_or(Path::new(".")))
            .and_then(|_| geom::write_atomic(&stored, serde_json::to_string_pretty(&r)?.as_bytes()))
            .with_context(|| format!("writing {}", stored.display()))?;
        results.push(r);
    }
    Ok(SuiteReport::new(results))
}

fn read_result(path: &Path) -> Option<SceneResult> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

impl SuiteReport {
    /// Gathers the mean and the worst over the scenes. A failed scene (no usable mesh)
    /// counts as 0 in the F-scores and the normal consistency and as all holes, and is
    /// left out of the other figures, which it has none of.
    pub fn new(scenes: Vec<SceneResult>) -> Self {
        type Get = fn(&SceneResult) -> Option<f64>;
        // (figure, higher is better, what a failed scene counts as)
        let keys: [(Get, bool, Option<f64>); 8] = [
            (|r| r.figures.fscore, true, Some(0.0)),
            (|r| r.figures.fscore_2cm, true, Some(0.0)),
            (|r| r.figures.objects_fscore, true, Some(0.0)),
            (|r| r.figures.structure_rms, false, None),
            (|r| r.figures.structure_holes, false, Some(1.0)),
            (|r| r.figures.normal_consistency, true, Some(0.0)),
            (|r| r.figures.heldout_psnr, true, None),
            (|r| r.figures.seconds, false, None),
        ];
        let figures: Vec<(Option<f64>, Option<f64>)> = keys
            .iter()
            .map(|&(get, higher, failed)| {
                let v: Vec<f64> = scenes
                    .iter()
                    .filter_map(|r| if r.ok() { get(r) } else { failed.or_else(|| get(r)) })
                    .filter(|v| v.is_finite())
                    .collect();
                if v.is_empty() {
                    return (None, None);
                }
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                let worst = if higher {
                    v.iter().copied().fold(f64::INFINITY, f64::min)
                } else {
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                };
                (Some(mean), Some(worst))
            })
            .collect();
        let pick = |f: fn(&(Option<f64>, Option<f64>)) -> Option<f64>| Figures {
            fscore: f(&figures[0]),
            fscore_2cm: f(&figures[1]),
            objects_fscore: f(&figures[2]),
            structure_rms: f(&figures[3]),
            structure_holes: f(&figures[4]),
            normal_consistency: f(&figures[5]),
            heldout_psnr: f(&figures[6]),
            seconds: f(&figures[7]),
        };
        SuiteReport { mean: pick(|p| p.0), worst: pick(|p| p.1), scenes }
    }

    /// Scenes that failed.
    pub fn failures(&self) -> impl Iterator<Item = &SceneResult> {
        self.scenes.iter().filter(|r| !r.ok())
    }

    /// The scene with the lowest F @ 5 cm, a failed one (no F-score) first: the one whose
    /// report to look at.
    pub fn worst_scene(&self) -> Option<&SceneResult> {
        self.scenes.iter().min_by(|a, b| a.figures.fscore.unwrap_or(-1.0).total_cmp(&b.figures.fscore.unwrap_or(-1.0)))
    }
}

fn cell(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |x| format!("{:.*}", digits, x * scale))
}

fn row(f: &mut std::fmt::Formatter<'_>, name: &str, a: &Figures, status: &str) -> std::fmt::Result {
    writeln!(
        f,
        "{name:<28} {:>6} {:>6} {:>6} {:>7} {:>6} {:>6} {:>6} {:>6}  {status}",
        cell(a.fscore, 1.0, 3),
        cell(a.fscore_2cm, 1.0, 3),
        cell(a.objects_fscore, 1.0, 3),
        cell(a.structure_rms, 100.0, 2),
        cell(a.structure_holes, 100.0, 1),
        cell(a.normal_consistency, 1.0, 3),
        cell(a.heldout_psnr, 1.0, 2),
        cell(a.seconds, 1.0, 0),
    )
}

impl std::fmt::Display for SuiteReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{:<28} {:>6} {:>6} {:>6} {:>7} {:>6} {:>6} {:>6} {:>6}",
            "scene", "F@5cm", "F@2cm", "objF", "RMS/cm", "holes%", "NC", "PSNR", "s"
        )?;
        for r in &self.scenes {
            row(f, &r.name, &r.figures, if r.ok() { "" } else { &r.status })?;
        }
        row(f, "mean", &self.mean, "")?;
        row(f, "worst", &self.worst, "")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(name: &str, f: Option<f64>, rms: Option<f64>, ok: bool) -> SceneResult {
        SceneResult {
            name: name.into(),
            status: if ok { "ok".into() } else { "failed: prior: nothing learned".into() },
            figures: Figures {
                fscore: f,
                fscore_2cm: f.map(|v| v / 2.0),
                objects_fscore: f,
                structure_rms: rms,
                structure_holes: rms.map(|r| r * 2.0),
                normal_consistency: f,
                heldout_psnr: ok.then_some(25.0),
                seconds: Some(10.0),
            },
        }
    }

    /// Mean and worst per figure; a failed scene is a zero F-score and no RMS.
    #[test]
    fn aggregate_counts_a_failure_as_zero_and_takes_the_worst_per_figure() {
        let r = SuiteReport::new(vec![
            result("a", Some(0.8), Some(0.02), true),
            result("b", Some(0.6), Some(0.04), true),
            result("c", None, None, false),
        ]);
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12;
        assert!(close(r.mean.fscore, 1.4 / 3.0) && close(r.worst.fscore, 0.0));
        assert_eq!(r.worst_scene().map(|s| s.name.as_str()), Some("c"), "the failed scene is the worst");
        assert!(close(r.mean.structure_rms, 0.03) && close(r.worst.structure_rms, 0.04));
        assert!(close(r.mean.structure_holes, (0.04 + 0.08 + 1.0) / 3.0) && close(r.worst.structure_holes, 1.0));
        assert!(close(r.mean.heldout_psnr, 25.0) && close(r.worst.seconds, 10.0));
        assert_eq!(r.failures().count(), 1);
        let json: serde_json::Value = serde_json::to_value(&r).unwrap();
        let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&json["mean"]), keys(&json["worst"]));
        let text = r.to_string();
        assert!(text.contains("failed: prior: nothing learned") && text.contains("worst"), "{text}");
        // Every row has as many columns as the header.
        let lines: Vec<&str> = text.lines().collect();
        let columns = |l: &str| l.split_whitespace().take_while(|w| !w.starts_with("failed")).count();
        assert!(lines.iter().all(|l| columns(l) == columns(lines[0])), "{text}");
    }
}
