//! `nerfprior prior`: a whole prior run in a folder — resolved configuration, periodic
//! checkpoints (atomic) with resume, progress, held-out evaluation with renders, the frozen
//! prior and `metrics.json`.
//!
//! Folder layout: `config.toml` (resolved), `checkpoint.safetensors` (full training state),
//! `prior.safetensors` (the frozen prior), `renders/NAME_{rgb,gt,depth,opacity}.png` for
//! held-out views, `log.jsonl` (one line per logged step) and `metrics.json`.

use crate::config::PriorConfig;
use crate::train::{TrainError, Trainer};
use data::Scene;
use serde::Serialize;
use std::path::Path;

/// A prior run: its folder, configuration, seed and how the loop runs it.
pub type RunOptions = stage::runner::RunOptions<PriorConfig>;

/// What `metrics.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct PriorMetrics {
    pub heldout_psnr: f64,
    pub heldout_ssim: f64,
    /// Median |rendered − true| z-depth over held-out pixels with valid metric depth (world units).
    pub depth_median_abs_error: Option<f64>,
    /// The same relative to the diagonal of the scene bounds.
    pub depth_median_abs_error_rel_diagonal: Option<f64>,
    /// The median error split by the texture of the photograph around the pixel (standard
    /// deviation of the grey level over 5 × 5 pixels above or below 0.03): photometric
    /// consistency fixes depth where there is texture and cannot on plain walls.
    pub depth_median_abs_error_textured: Option<f64>,
    pub depth_median_abs_error_plain: Option<f64>,
    /// Median of rendered − true z-depth (world units): positive when the prior's surfaces
    /// lie behind the true ones, negative when its density stands in front of them.
    pub depth_median_signed_error: Option<f64>,
    pub iterations: usize,
    pub train_seconds: f64,
    pub rays_per_s: f64,
    pub samples_per_s: f64,
    /// Held-out views the figures are computed on ([`render::heldout::plan`]: at most 12,
    /// evenly spread), each seen at `1/heldout_bin` of its size (their rays within a fifth
    /// of the rays trained).
    pub heldout_views: usize,
    pub heldout_bin: u32,
    pub final_train_psnr: f64,
    pub resolution: [usize; 3],
    /// Whether the background behind the box was learned (`background` in the config).
    pub learned_background: bool,
}

/// Grey-level standard deviation above which a pixel's neighbourhood counts as textured.
const TEXTURED_STD: f32 = 0.03;

fn io_err(path: &Path, e: std::io::Error) -> TrainError {
    TrainError::Invalid(format!("{}: {e}", path.display()))
}

impl stage::runner::Trainable for Trainer<'_> {
    type Log = crate::train::StepLog;
    type Error = TrainError;

    fn step(&self) -> usize {
        self.step
    }

    fn train_step(&mut self) -> Result<stage::runner::StepReport<Self::Log>, TrainError> {
        let l = Trainer::train_step(self)?;
        Ok(stage::runner::StepReport {
            log: l,
            rays: self.config.batch_rays as u64,
            samples: l.samples as u64,
            psnr: l.psnr as f64,
            figures: vec![("loss", l.loss as f64), ("samples/ray", l.samples as f64 / self.config.batch_rays as f64)],
            notable: false,
        })
    }

    fn ledger(&self) -> engine::checkpoint::RunLedger {
        self.ledger
    }

    fn set_ledger(&mut self, ledger: engine::checkpoint::RunLedger) {
        self.ledger = ledger;
    }

    fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        Trainer::save_checkpoint(self, path)
    }

    fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        Trainer::load_checkpoint(self, path)
    }

    fn io_error(path: &Path, e: std::io::Error) -> TrainError {
        io_err(path, e)
    }
}

/// Trains (or resumes) the prior on `scene` and writes the run folder.
pub fn run(scene: &Scene, opts: &RunOptions) -> Result<PriorMetrics, TrainError> {
    // The trainer checks the configuration and the scene first, so a refused run leaves
    // the output folder as it was (a finished run's config.toml is not overwritten).
    let mut trainer = Trainer::new(scene, opts.config.config.clone(), opts.seed)?;
    stage::runner::train(&mut trainer, "prior", opts.config.config.iterations, opts)?;
    let prior_path = opts.out.join("prior.safetensors");
    trainer.prior().save(&prior_path)?;
    let metrics = evaluate(scene, &trainer, opts)?;
    let mpath = opts.out.join("metrics.json");
    let text = serde_json::to_string_pretty(&metrics).unwrap_or_default();
    geom::write_atomic(&mpath, text.as_bytes()).map_err(|e| io_err(&mpath, e))?;
    Ok(metrics)
}

fn evaluate(scene: &Scene, t: &Trainer, opts: &RunOptions) -> Result<PriorMetrics, TrainError> {
    let engine::checkpoint::RunLedger { train_seconds, rays, samples, psnr: last_psnr } = t.ledger;
    let mut psnrs = Vec::new();
    let mut ssims = Vec::new();
    let mut depth_err = Vec::new();
    let mut depth_signed = Vec::new();
    let (mut err_textured, mut err_plain) = (Vec::new(), Vec::new());
    let renders = opts.out.join("renders");
    if opts.renders {
        geom::create_dir_all(&renders).map_err(|e| io_err(&renders, e))?;
    }
    let plan = render::heldout::plan(scene, rays);
    let mut bar = opts.progress("held-out views", plan.frames.len(), 0, "views");
    for (done, &i) in plan.frames.iter().enumerate() {
        let fr = t.render_frame_at(i, plan.bin)?;
        let (w, h) = (fr.width as usize, fr.height as usize);
        psnrs.push(render::losses::image_psnr(&fr.color, &fr.target));
        ssims.push(render::losses::ssim(&fr.color, &fr.target, w, h)? as f64);
        if let Some(Some(d)) = scene.depths.get(i) {
            if d.kind == data::DepthKind::Metric {
                for (j, &[col, row]) in fr.pixels.iter().enumerate() {
                    if let (Some(gt), true) = (d.get(col, row), fr.depth[j] > 0.0) {
                        let signed = fr.depth[j] as f64 - gt;
                        let e = signed.abs();
                        depth_err.push(e);
                        depth_signed.push(signed);
                        if scene.images[i].texture_std(col, row) > TEXTURED_STD {
                            err_textured.push(e);
                        } else {
                            err_plain.push(e);
                        }
                    }
                }
            }
        }
        if opts.renders {
            use data::image::Image8;
            let (w, h) = (fr.width, fr.height);
            let name = &scene.frames[i].name;
            for (suffix, img) in [
                ("rgb", Image8::from_unit(w, h, &fr.color)),
                ("gt", Image8::from_unit(w, h, &fr.target)),
                ("depth", Image8::depth(w, h, &fr.depth)),
                ("opacity", Image8::grey(w, h, &fr.opacity, 1.0)),
            ] {
                let p = renders.join(format!("{name}_{suffix}.png"));
                geom::write_atomic(&p, &img.to_png()).map_err(|e| io_err(&p, e))?;
            }
        }
        bar.update(done + 1, (done + 1) as f64, &[("PSNR", psnrs[done])]);
    }
    let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let median = |mut v: Vec<f64>| {
        if v.is_empty() {
            return None;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        Some(v[v.len() / 2])
    };
    let dmed = median(depth_err);
    let (dtex, dplain) = (median(err_textured), median(err_plain));
    Ok(PriorMetrics {
        heldout_psnr: mean(&psnrs),
        heldout_ssim: mean(&ssims),
        depth_median_abs_error: dmed,
        depth_median_abs_error_rel_diagonal: dmed.map(|d| d / scene.bounds.diagonal()),
        depth_median_abs_error_textured: dtex,
        depth_median_abs_error_plain: dplain,
        depth_median_signed_error: median(depth_signed),
        iterations: t.step,
        train_seconds,
        rays_per_s: rays as f64 / train_seconds.max(1e-9),
        samples_per_s: samples as f64 / train_seconds.max(1e-9),
        heldout_views: plan.frames.len(),
        heldout_bin: plan.bin,
        final_train_psnr: last_psnr,
        resolution: t.field.config.resolution,
        learned_background: t.field.environment.is_some(),
    })
}
