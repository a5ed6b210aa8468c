//! The whole reconstruction in one call ([`reconstruct`]): load the dataset (any format),
//! train the prior (`OUT/prior`), train the surface with it (`OUT/surface`, whose
//! `mesh.ply` is the result, in the dataset's world frame), evaluate against a ground-truth
//! mesh when one is given (`OUT/surface/mesh.eval.json`), and gather every stage's figures
//! in `OUT/metrics.json`.
//!
//! A stage whose finished output is already in its folder (`prior/metrics.json`,
//! `surface/metrics.json`) is not run again, and an interrupted stage continues from its
//! last checkpoint, so the same command after a kill resumes where it stopped.

pub mod ablate;
pub mod checks;
pub mod prepare;
pub mod suite;
pub mod tsdf;

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What [`reconstruct`] does.
#[derive(Debug, Clone)]
pub struct Options {
    pub out: PathBuf,
    /// The stages' configurations, each key with the layer that set it.
    pub prior: stage::Layered<prior::config::PriorConfig>,
    pub surface: stage::Layered<surface::SurfaceConfig>,
    /// Ground-truth mesh to evaluate against (world frame of the dataset).
    pub gt: Option<PathBuf>,
    /// The region the evaluation keeps (world frame); the scene's bounds when `None`. A
    /// benchmark scores every layout of a scene in the same region, so that a box the
    /// photographs give, tighter than the declared one, cannot drop ground truth it cuts.
    pub eval_bounds: Option<geom::Aabb>,
    pub protocol: eval::Protocol,
    pub downscale: u32,
    pub seed: u64,
    pub quiet: bool,
    /// What the surface configuration may be changed in once the prior is trained and
    /// surveyed (see [`Adapt`]).
    pub adapt: Adapt,
}

/// The surface configuration's changes [`reconstruct`] may make from what the trained
/// prior says of the scene ([`prior::survey::Survey`] over the training rays). Both are for
/// a configuration picked automatically; a configuration the user chose is left as it is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Adapt {
    /// A sphere start becomes the inverted start with the camera free-space term when the
    /// scene surrounds or underlies the cameras ([`prior::survey::Survey::scene_around_cameras`]:
    /// the prior stops nearly every training ray inside its box, or the rays it stops end at
    /// the box's faces): an object on a ground or before a wall has no background for the
    /// sphere's outside, and a sphere inside the box cannot reach a ground the box cuts.
    pub start: bool,
    /// The prior's geometry is trusted ([`surface::SurfaceConfig::trust_prior`]) when the
    /// rays it stops, it stops sharply ([`prior::survey::Survey::sharp`]). Off where the
    /// surface gets sensor depth itself: direct depth supervision does better than routing
    /// the depth through the prior (docs/experiments/2026-12-13-7scenes-and-sensor-depth.md).
    /// In a closed scene ([`prior::survey::Survey::closed`]) L_σ then matches only the
    /// prior's opaque core ([`surface::SurfaceConfig::occupied_core_only`]) and the plane
    /// sweep's points are held on the zero level ([`surface::SurfaceConfig::hold_sweep_points`]).
    pub trust: bool,
}

impl Adapt {
    /// Both changes, for a configuration picked automatically.
    pub const AUTO: Adapt = Adapt { start: true, trust: true };

    /// Applies the changes the survey calls for to `config`; returns what was changed, in
    /// words, for the log and the run's metrics.
    pub fn apply(self, survey: &prior::survey::Survey, config: &mut surface::SurfaceConfig) -> Vec<String> {
        let mut changed = Vec::new();
        if self.start && !config.inverted && survey.scene_around_cameras() {
            config.start_inside_scene();
            let why = if survey.fills_view() {
                format!(
                    "the prior stops {:.0} % of the training rays inside its box (≥ {:.0} %): little background shows for a sphere's outside",
                    100.0 * survey.coverage,
                    100.0 * prior::survey::Survey::FILLS_VIEW
                )
            } else {
                format!(
                    "{:.0} % of the rays the prior stops end at the face of its box they leave by (≥ {:.0} %): the scene runs on past the box, out of a sphere's reach",
                    100.0 * survey.at_faces,
                    100.0 * prior::survey::Survey::AT_FACES
                )
            };
            changed.push(format!("inverted start with free space at the cameras: {why}"));
        }
        if self.trust && survey.sharp() {
            config.trust_prior();
            let (core, sweep) = if survey.closed() {
                config.occupied_core_only();
                config.hold_sweep_points();
                (
                    format!(", its opaque core: it stops {:.0} % of the rays, a closed scene", 100.0 * survey.coverage),
                    format!(
                        "; the plane sweep's points held on the zero level (weight {})",
                        config.sweep_points.weight
                    ),
                )
            } else {
                (String::new(), String::new())
            };
            changed.push(format!(
                "the prior's geometry trusted (λ1 = {} held where the prior's alpha > {}{core}; 32 fine points from the prior; no curvature{sweep}): its opacity rises over {:.1} % of the box diagonal (< {:.0} %)",
                config.lambda_sigma,
                config.sigma_occupied_alpha,
                100.0 * survey.rise.unwrap_or(f64::NAN),
                100.0 * prior::survey::Survey::SHARP
            ));
        }
        changed
    }
}

/// `OUT/metrics.json`: each stage's verdict, the prior's, the surface's and (with a ground
/// truth) the evaluation's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub status: checks::Status,
    pub prior: serde_json::Value,
    pub surface: serde_json::Value,
    pub evaluation: Option<serde_json::Value>,
    /// What the prior says of the scene along the training rays.
    pub survey: Option<prior::survey::Survey>,
    /// How the surface configuration was changed because of it (empty: not at all).
    pub surface_adapted: Vec<String>,
    pub mesh: PathBuf,
    /// The run's `report.html`.
    pub report: PathBuf,
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", path.display()))
}

/// Runs (or resumes) the pipeline on the dataset at `data`. A stage whose result is useless
/// ([`checks`]) stops the run with an error that says why and what to try; `metrics.json`
/// and the report are still written, with the failure first.
pub fn reconstruct(data: &Path, opts: &Options) -> Result<Report> {
    let scene = data::load(data, &data::LoadOptions { downscale: opts.downscale, ..Default::default() })?;
    geom::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let prior_dir = opts.out.join("prior");
    let frozen = finished_prior(&scene, &prior_dir, &opts.prior, opts.seed, true, opts.quiet)?;
    let survey = prior::survey::survey(&frozen, &scene, SURVEY_RAYS, opts.seed);
    let surf_dir = opts.out.join("surface");
    let mut report = Report {
        status: checks::Status::default(),
        prior: read_json(&prior_dir.join("metrics.json"))?,
        surface: serde_json::Value::Null,
        evaluation: None,
        survey,
        surface_adapted: Vec::new(),
        mesh: surf_dir.join("mesh.ply"),
        report: opts.out.join("report.html"),
    };
    let checked = checks::check_prior(scene.kind, &report.prior, report.survey.as_ref().map(|s| s.coverage));
    report.status.prior = checks::Status::verdict(&checked);
    if let Err(why) = checked {
        return Err(failed(&scene, data, opts, &report, "prior", &why));
    }
    let surface_config = adapted_surface(opts, &mut report, &surf_dir);
    finished_surface(&scene, Some(&frozen), &surf_dir, &surface_config, opts.seed, true, opts.quiet)?;
    report.surface = read_json(&surf_dir.join("metrics.json"))?;
    let checked = checks::check_surface(&report.prior, &report.surface);
    report.status.surface = checks::Status::verdict(&checked);
    if let Err(why) = checked {
        return Err(failed(&scene, data, opts, &report, "surface", &why));
    }
    if let Some(gt) = &opts.gt {
        let m = score_mesh(&report.mesh, gt, &scene, opts.eval_bounds, &opts.protocol, opts.seed)?;
        let text = serde_json::to_string_pretty(&m)?;
        let p = surf_dir.join("mesh.eval.json");
        geom::write_atomic(&p, text.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
        report.evaluation = Some(serde_json::to_value(&m)?);
        report.status.evaluation = "ok".into();
    }
    write_run_report(&scene, data, opts, &report)?;
    Ok(report)
}

/// The surface configuration with the changes the prior's survey calls for (recorded in
/// `report.surface_adapted`, and printed).
fn adapted_surface(opts: &Options, report: &mut Report, surf_dir: &Path) -> stage::Layered<surface::SurfaceConfig> {
    let mut surface_config = opts.surface.clone();
    if let Some(s) = &report.survey {
        surface_config.change("the prior's survey", |c| report.surface_adapted = opts.adapt.apply(s, c));
    }
    if !opts.quiet {
        if let Some(s) = &report.survey {
            eprintln!("prior survey: {s}");
        }
        for c in &report.surface_adapted {
            eprintln!("surface: {c}");
        }
    }
    // A surface finished by an earlier call is kept as it is: say so where its configuration
    // is not the one this call would train.
    if surf_dir.join("metrics.json").exists() {
        let stored = std::fs::read_to_string(surf_dir.join("config.toml")).unwrap_or_default();
        if surface::SurfaceConfig::from_toml(&stored, "config.toml").ok().as_ref() != Some(&surface_config.config) {
            let note = format!(
                "not applied: the surface in {} was finished earlier with its own configuration (its config.toml); remove that folder to train it again",
                surf_dir.display()
            );
            if !opts.quiet {
                eprintln!("surface: {note}");
            }
            report.surface_adapted = vec![note];
        }
    }
    surface_config
}

/// `metrics.json`, the mesh's pictures and `report.html` of the run folder.
fn write_run_report(scene: &data::Scene, data: &Path, opts: &Options, report: &Report) -> Result<()> {
    let p = opts.out.join("metrics.json");
    geom::write_atomic(&p, serde_json::to_string_pretty(report)?.as_bytes())
        .with_context(|| format!("writing {}", p.display()))?;
    if report.mesh.is_file() {
        // Error pictures only once the mesh was scored: the threshold saturates them.
        let threshold = report.evaluation.as_ref().and_then(|e| e.get("threshold")).and_then(|t| t.as_f64());
        let gt = opts.gt.as_deref().zip(threshold);
        mesh_views(scene, &report.mesh, gt, &opts.out.join("surface").join("renders"))?;
    }
    let title = format!("nerfprior: {}", data.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
    report::write(&opts.out, &report::Options { up: Some(camera_up(scene)), title, ..Default::default() })?;
    Ok(())
}

/// The error of a stage that failed its check, after the run's metrics and report have
/// been written with the failure.
fn failed(scene: &data::Scene, data: &Path, opts: &Options, report: &Report, stage: &str, why: &str) -> anyhow::Error {
    if let Err(e) = write_run_report(scene, data, opts, report) {
        return e.context(format!("{stage}: {why}"));
    }
    anyhow::anyhow!("{stage}: {why} (the run's metrics.json and {} say so)", report.report.display())
}

/// Training rays the prior is surveyed along before the surface is configured (under a
/// second on 2 cores).
const SURVEY_RAYS: usize = 4096;

/// The frozen prior of run folder `dir`, trained there first unless its finished output
/// (`metrics.json`) exists; an interrupted run continues from its checkpoint.
pub(crate) fn finished_prior(
    scene: &data::Scene,
    dir: &Path,
    config: &stage::Layered<prior::config::PriorConfig>,
    seed: u64,
    renders: bool,
    quiet: bool,
) -> Result<prior::Prior> {
    if !dir.join("metrics.json").exists() {
        let ro = prior::run::RunOptions {
            out: dir.to_path_buf(),
            config: config.clone(),
            seed,
            resume: true,
            checkpoint_every: 100,
            renders,
            quiet,
        };
        prior::run::run(scene, &ro)?;
    } else if !quiet {
        eprintln!("prior: finished output found in {}, not trained again", dir.display());
        // Kept as it is, as the surface is: say so where it was made with another
        // configuration than the one this call asks for.
        let stored = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
        let same = prior::config::PriorConfig::from_toml(&stored, "config.toml")
            .is_ok_and(|c| c.same_run_as(&config.config, scene));
        if !same {
            eprintln!(
                "prior: note: it was trained with its own configuration (its config.toml), not the one asked for now; remove {} to train it again",
                dir.display()
            );
        }
    }
    let file = dir.join("prior.safetensors");
    let p = prior::Prior::load(&file).with_context(|| format!("loading {}", file.display()))?;
    p.check_scene(scene).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(p)
}

/// Trains the surface into run folder `dir` unless its finished output (`metrics.json`)
/// exists; an interrupted run continues from its checkpoint.
pub(crate) fn finished_surface(
    scene: &data::Scene,
    frozen: Option<&prior::Prior>,
    dir: &Path,
    config: &stage::Layered<surface::SurfaceConfig>,
    seed: u64,
    renders: bool,
    quiet: bool,
) -> Result<()> {
    if !dir.join("metrics.json").exists() {
        let so = surface::RunOptions {
            out: dir.to_path_buf(),
            config: config.clone(),
            seed,
            resume: true,
            checkpoint_every: 200,
            renders,
            quiet,
        };
        surface::run(scene, frozen, &so)?;
    } else if !quiet {
        eprintln!("surface: finished output found in {}, not trained again", dir.display());
    }
    Ok(())
}

/// Scores `mesh` against `gt` with the scene's cameras, in `bounds` (the scene's when
/// `None`).
pub(crate) fn score_mesh(
    mesh: &Path,
    gt: &Path,
    scene: &data::Scene,
    bounds: Option<geom::Aabb>,
    protocol: &eval::Protocol,
    seed: u64,
) -> Result<eval::Metrics> {
    let views: Vec<eval::View> = scene.frames.iter().map(|f| eval::View::new(f.intrinsics, f.pose)).collect();
    Ok(eval::evaluate_files(mesh, gt, &views, Some(bounds.unwrap_or(scene.bounds)), protocol, seed)?)
}

/// The world "up" the cameras agree on: the mean of their up axes (camera −y).
pub fn camera_up(scene: &data::Scene) -> [f64; 3] {
    let sum = scene.frames.iter().fold(glam::DVec3::ZERO, |acc, f| acc - f.pose.rotation.y_axis);
    let up = sum.normalize_or_zero();
    if up == glam::DVec3::ZERO {
        [0.0, 0.0, 1.0]
    } else {
        up.to_array()
    }
}

/// `RENDERS/NAME_normals.png`: the mesh's normals seen from each held-out camera the
/// stages rendered ([`render::heldout::plan`]), for the report; with a ground truth `(gt,
/// threshold)`, `RENDERS/NAME_error.png` too: the mesh coloured by its signed distance to
/// the truth (white on it, red in front, blue behind, saturated at the threshold), which
/// shows where a figure is lost. Views already there are kept.
fn mesh_views(scene: &data::Scene, mesh: &Path, gt: Option<(&Path, f64)>, renders: &Path) -> Result<()> {
    let missing = |i: usize, suffix: &str| !renders.join(format!("{}_{suffix}.png", scene.frames[i].name)).exists();
    let frames = render::heldout::frames(scene);
    let normals: Vec<usize> = frames.iter().copied().filter(|&i| missing(i, "normals")).collect();
    let errors: Vec<usize> = match gt {
        Some(_) => frames.iter().copied().filter(|&i| missing(i, "error")).collect(),
        None => Vec::new(),
    };
    if (normals.is_empty() && errors.is_empty()) || !renders.is_dir() {
        return Ok(());
    }
    let mut m = geom::read_mesh(mesh)?;
    let bvh = geom::Bvh::build(&m);
    for i in normals {
        let f = &scene.frames[i];
        write_mesh_view(&m, &bvh, f, eval::view::Shading::Normals, &renders.join(format!("{}_normals.png", f.name)))?;
    }
    if let Some((gt_path, threshold)) = gt.filter(|_| !errors.is_empty()) {
        let truth = geom::read_mesh(gt_path)?;
        m.colors = Some(eval::view::error_colors(&m, &truth, threshold, eval::view::error_density(threshold)));
        for i in errors {
            let f = &scene.frames[i];
            write_mesh_view(&m, &bvh, f, eval::view::Shading::Colors, &renders.join(format!("{}_error.png", f.name)))?;
        }
    }
    Ok(())
}

/// A picture of mesh `m` (with its BVH) from frame `f`'s camera, written as PNG to `path`.
pub fn write_mesh_view(
    m: &geom::TriMesh,
    bvh: &geom::Bvh,
    f: &data::Frame,
    shading: eval::view::Shading,
    path: &Path,
) -> Result<()> {
    let px = eval::view::render(m, bvh, &f.intrinsics, &f.pose, shading);
    let img = data::image::Image8 { width: f.intrinsics.width, height: f.intrinsics.height, data: px };
    geom::write_atomic(path, &img.to_png()).with_context(|| format!("writing {}", path.display()))
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let num = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
        writeln!(
            f,
            "prior    held-out PSNR {:.2} dB, SSIM {:.3}, {:.0} s",
            num(&self.prior, "heldout_psnr"),
            num(&self.prior, "heldout_ssim"),
            num(&self.prior, "train_seconds")
        )?;
        if let Some(s) = &self.survey {
            writeln!(f, "survey   {s}")?;
        }
        for c in &self.surface_adapted {
            writeln!(f, "surface  {c}")?;
        }
        writeln!(
            f,
            "surface  held-out PSNR {:.2} dB, {:.0} s, {} faces",
            num(&self.surface, "heldout_psnr"),
            num(&self.surface, "train_seconds"),
            num(&self.surface, "mesh_faces")
        )?;
        if let Some(e) = &self.evaluation {
            writeln!(
                f,
                "mesh     accuracy {:.3}, completeness {:.3}, normal consistency {:.3}, F-score {:.3} (2 cm: {:.3}), objects F-score {:.3}",
                num(e, "accuracy"),
                num(e, "completeness"),
                num(e, "normal_consistency"),
                num(e, "fscore"),
                num(e, "fscore_2cm"),
                num(e, "objects_fscore")
            )?;
        }
        writeln!(f, "mesh     {}", self.mesh.display())?;
        write!(f, "report   {}", self.report.display())
    }
}

/// The quality/time trade-off of `reconstruct --quality`: scales the presets' iteration
/// counts and the mesh resolution. Every schedule is a fraction of its run, so a longer run
/// keeps the same shape of schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quality {
    /// The presets' own iteration counts and mesh resolution.
    Fast,
    /// Twice the surface iterations, 1.5× the prior's, a 384³ mesh.
    Balanced,
    /// Four times the surface iterations, twice the prior's, a 512³ mesh.
    Best,
}

impl Quality {
    /// (prior iteration factor, surface iteration factor, mesh resolution at least).
    fn factors(self) -> (f64, f64, usize) {
        match self {
            Quality::Fast => (1.0, 1.0, 0),
            Quality::Balanced => (1.5, 2.0, 384),
            Quality::Best => (2.0, 4.0, 512),
        }
    }

    /// Applies the trade-off to the prior's configuration (as layer `--quality NAME`).
    pub fn apply_prior(self, prior: &mut stage::Layered<prior::config::PriorConfig>) {
        let (fp, _, _) = self.factors();
        prior.change(&format!("--quality {}", self.name()), |c| {
            c.iterations = (c.iterations as f64 * fp).round() as usize;
        });
    }

    /// Applies the trade-off to the surface's configuration (as layer `--quality NAME`).
    pub fn apply_surface(self, surface: &mut stage::Layered<surface::SurfaceConfig>) {
        let (_, fs, res) = self.factors();
        surface.change(&format!("--quality {}", self.name()), |c| {
            c.iterations = (c.iterations as f64 * fs).round() as usize;
            c.mesh_resolution = c.mesh_resolution.max(res);
        });
    }

    pub fn name(self) -> &'static str {
        match self {
            Quality::Fast => "fast",
            Quality::Balanced => "balanced",
            Quality::Best => "best",
        }
    }
}

impl std::str::FromStr for Quality {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "fast" => Ok(Quality::Fast),
            "balanced" => Ok(Quality::Balanced),
            "best" => Ok(Quality::Best),
            _ => anyhow::bail!("unknown quality '{s}' (expected fast, balanced or best)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Adapt;
    use prior::survey::Survey;
    use surface::{Preset, SurfaceConfig};

    fn survey(coverage: f64, rise: f64) -> Survey {
        Survey { rays: 4096, coverage, opaque: coverage, rise: rise.is_finite().then_some(rise), at_faces: 0.0 }
    }

    #[test]
    fn the_survey_changes_only_what_it_calls_for() {
        let object = SurfaceConfig::preset(Preset::Object);
        let indoor = SurfaceConfig::preset(Preset::Indoor);
        // An object before a background, a hazy prior: nothing changes.
        let mut c = object.clone();
        assert!(Adapt::AUTO.apply(&survey(0.3, 0.2), &mut c).is_empty());
        assert_eq!(c.to_toml(), object.to_toml());
        // The view filled (an object on a ground): the indoor start, nothing else.
        let mut c = object.clone();
        let changed = Adapt::AUTO.apply(&survey(0.95, 0.2), &mut c);
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(c.inverted && c.init_radius == indoor.init_radius && c.camera_free_space == indoor.camera_free_space);
        assert_eq!((c.lambda_sigma, c.fine_samples), (object.lambda_sigma, object.fine_samples));
        // A sky behind it left out of the box by a learned background: fewer rays stopped,
        // but those stopped end at the box's faces (the ground it cuts): the same start.
        let mut c = object.clone();
        let changed = Adapt::AUTO.apply(&Survey { at_faces: 0.97, ..survey(0.7, 0.2) }, &mut c);
        assert!(c.inverted && changed.len() == 1 && changed[0].contains("they leave by"), "{changed:?}");
        // An object held inside the box, or too few rays stopped to say: the sphere stays.
        let mut c = object.clone();
        assert!(Adapt::AUTO.apply(&Survey { at_faces: 0.2, ..survey(0.7, 0.2) }, &mut c).is_empty());
        assert!(Adapt::AUTO.apply(&Survey { at_faces: 1.0, ..survey(0.005, 0.2) }, &mut c).is_empty());
        // Sharp as well: the prior trusted on top.
        let mut c = object.clone();
        assert_eq!(Adapt::AUTO.apply(&survey(0.95, 0.01), &mut c).len(), 2);
        assert!(c.inverted && c.lambda_sigma == 3.0 && c.prior_final_factor == 1.0 && c.fine_samples == 32);
        // A room is already started inside; a sharp prior is trusted; a hazy one is not.
        let mut c = indoor.clone();
        assert_eq!(Adapt::AUTO.apply(&survey(1.0, 0.01), &mut c).len(), 1);
        assert_eq!(c.lambda_sigma, 3.0);
        // Every ray stopped (a closed room): L_σ on the prior's opaque core only and the sweep
        // points held; most but not all (as in a capture): neither.
        assert_eq!((c.sigma_occupied_alpha, c.sweep_points.weight), (0.98, 1.0));
        let mut c = indoor.clone();
        Adapt::AUTO.apply(&survey(0.95, 0.01), &mut c);
        assert_eq!((c.lambda_sigma, c.sigma_occupied_alpha), (3.0, indoor.sigma_occupied_alpha));
        assert_eq!(c.sweep_points.weight, 0.0);
        let mut c = indoor.clone();
        assert!(Adapt::AUTO.apply(&survey(1.0, 0.28), &mut c).is_empty());
        // Switched off, or only in part.
        let mut c = object.clone();
        assert!(Adapt::default().apply(&survey(1.0, 0.01), &mut c).is_empty());
        assert_eq!(c.to_toml(), object.to_toml());
        let mut c = object.clone();
        Adapt { start: false, trust: true }.apply(&survey(1.0, 0.01), &mut c);
        assert!(!c.inverted && c.lambda_sigma == 3.0);
        // No rise measured (too few rays reached 0.9): not sharp.
        let mut c = indoor.clone();
        assert!(Adapt::AUTO.apply(&survey(0.0, f64::NAN), &mut c).is_empty());
    }
}
