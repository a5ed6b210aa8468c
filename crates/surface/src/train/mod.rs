//! Training the SDF (paper Eq. 11 and the terms documented in [`crate::losses`]):
//!
//!   L = L_rgb + λ1(t)·L_σ + λ2(t)·L_c + λ3·L_eik + λ4·L_depth + the optional terms.
//!
//! One step ([`Trainer::train_step`]):
//! 1. draw the batch ([`batch`]): training rays, the multi-view constraint's source rays
//!    through each reference ray's surface crossing that the prior's visibility check
//!    passes (§3.2), depth-consistency patches (§3.3), `+mono` groups, and the random
//!    draws of every term;
//! 2. sample each ray ([`sampling`]): K + 1 stratified points inside the scene box, with
//!    optional fine points; the prior's density and colour at each section (L_σ, L_c);
//! 3. render in parallel chunks of rays ([`chunk`]): SDF and features, NeuS section
//!    opacities, colour, volume rendering, the terms on rendered rays and the backward pass
//!    down to per-sample hash-feature gradients;
//! 4. the terms on SDF values at points of their own (eikonal, curvature, camera free
//!    space, sweep points, depth on crossings), gathered by
//!    [`crate::losses::PointSum`];
//! 5. one level-parallel scatter into the hash tables, and Adam on the named groups
//!    ([`Optimizers`]).
//!
//! A step whose loss or gradients are not finite is not applied: the trainer restores the
//! last good state (kept every [`GOOD_EVERY`] steps), halves the learning rates and goes on.

mod batch;
mod chunk;
mod sampling;
mod state;

use crate::config::SurfaceConfig;
use crate::field::{FieldConfig, FieldWs, SdfField};
use crate::losses::camera_free_space::CameraFreeSpace;
use crate::losses::depth_consistency::CrossingDepth;
use crate::losses::eikonal::{Curvature, Eikonal};
use crate::losses::manhattan::Manhattan;
use crate::losses::mono::{ChunkNormals, MonoDepth};
use crate::losses::prior_density::{self, PriorTargets, Sections, Thresholds};
use crate::losses::sensor_depth::SensorDepth;
use crate::losses::sweep_points::SweepPoints;
use crate::losses::{color, PointGrads, PointSum, RayTerm, SdfAt};
use batch::StepBatch;
use chunk::{Chunk, ChunkInputs, Samples};
use data::Scene;
use engine::checkpoint::CheckpointError;
use engine::{Adam, AdamConfig, Schedule};
use prior::Prior;
use rayon::prelude::*;
use render::environment::{self, Environment};
use render::{Aabb32, RaySampler, RenderOptions, Rng};

/// Rays per parallel task.
const RAY_CHUNK: usize = 64;
/// Fixed inverse deviation of the up-sampling pass (NeuS's first round uses 64).
pub const UPSAMPLE_S: f32 = 64.0;
/// Steps between snapshots of the last good state.
pub const GOOD_EVERY: usize = 50;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Render(#[from] render::RenderError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{0}")]
    Invalid(String),
}

/// Loss terms of one step (unweighted means, and the weights in force).
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StepLog {
    pub step: usize,
    pub loss: f32,
    pub rgb: f32,
    pub psnr: f32,
    pub sigma: f32,
    pub color: f32,
    pub eikonal: f32,
    /// Mean |Δf| at the curvature term's points on the surface (0 while its weight is 0).
    pub curvature: f32,
    /// Mean 1 − |n·aₖ| at the Manhattan term's points on plain surfaces (0 while it is off).
    pub manhattan: f32,
    pub lambda_sigma: f32,
    pub lambda_color: f32,
    pub s: f32,
    /// Whether the step was rejected (non-finite) and the state rolled back.
    pub rolled_back: bool,
    /// Source-view rays added by the multi-view constraint (of `multiview_candidates`
    /// projections that passed the visibility check).
    pub multiview_rays: usize,
    pub multiview_candidates: usize,
    /// Depth-consistency loss (mean over the patches drawn, zero for those failing a
    /// confidence sign) and how many passed both signs.
    pub depth: f32,
    pub depth_patches: usize,
    /// Sensor-depth L1 (`+depth`; normalised units, mean over the rays with a valid depth)
    /// and how many rays had one.
    pub sensor_depth: f32,
    pub sensor_depth_rays: usize,
    /// Mean hinge max(0, m − f) at the training cameras (0 when they are all in free space).
    pub camera_free_space: f32,
    /// Mean banded |f| at the sweep points drawn, and how many the sweep found in all.
    pub sweep_points: f32,
    pub sweep_points_total: usize,
    /// `+mono`: scale-and-shift invariant depth loss (mean over the groups with a
    /// determined fit), normal loss (mean over the rays with a normal) and the rays drawn.
    pub mono_depth: f32,
    pub mono_normal: f32,
    pub mono_rays: usize,
}

/// The optimiser's parameter groups, each with its own Adam state and learning rate.
#[derive(Clone)]
pub struct Optimizers {
    pub grid: Adam,
    pub sdf_mlp: Adam,
    pub color_mlp: Adam,
    /// ln s, the NeuS inverse deviation.
    pub log_s: Adam,
    /// The learned background's coefficients (empty when it is fixed).
    pub background: Adam,
}

impl Optimizers {
    /// The groups for `field` at `step` of a run with `cfg`: warm-up then cosine decay,
    /// every rate scaled by `lr_scale`.
    fn new(field: &SdfField, cfg: &SurfaceConfig, step: usize, lr_scale: f32) -> Self {
        let total = cfg.iterations;
        let warmup = (cfg.warmup * total as f64) as usize;
        let schedule = Schedule::WarmupCosine { warmup, total, min_factor: cfg.lr_min_factor };
        let grid = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
        let mlp = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-8 };
        let mk = |n, lr: f32, c| {
            let mut a = Adam::new(n, lr * lr_scale, schedule, c);
            a.step = step;
            a
        };
        Optimizers {
            grid: mk(field.encoder.params().len(), cfg.lr_grid, grid),
            sdf_mlp: mk(field.sdf_mlp.params.len(), cfg.lr_mlp, mlp),
            color_mlp: mk(field.color_mlp.params.len(), cfg.lr_mlp, mlp),
            log_s: mk(1, cfg.lr_s, mlp),
            background: mk(Environment::param_count(field.environment.as_ref()), environment::LEARNING_RATE, mlp),
        }
    }

    /// The groups in the checkpoint's order (`adam0` … `adam4`).
    fn to_array(&self) -> [Adam; 5] {
        [self.grid.clone(), self.sdf_mlp.clone(), self.color_mlp.clone(), self.log_s.clone(), self.background.clone()]
    }

    fn from_array([grid, sdf_mlp, color_mlp, log_s, background]: [Adam; 5]) -> Self {
        Optimizers { grid, sdf_mlp, color_mlp, log_s, background }
    }

    fn groups_mut(&mut self) -> [&mut Adam; 5] {
        [&mut self.grid, &mut self.sdf_mlp, &mut self.color_mlp, &mut self.log_s, &mut self.background]
    }
}

pub struct Trainer<'a> {
    pub config: SurfaceConfig,
    pub field: SdfField,
    opt: Optimizers,
    pub(crate) sampler: RaySampler<'a>,
    pub(crate) prior: Option<&'a Prior>,
    bbox: Aabb32,
    pub step: usize,
    rng: Rng,
    background: [f32; 3],
    pub rays_done: u64,
    /// The run's figures so far, kept in the checkpoint (updated by the caller before
    /// each save; see [`engine::checkpoint::RunLedger`]).
    pub ledger: engine::checkpoint::RunLedger,
    /// The last step's terms, kept in the checkpoint so a run resumed at its last step
    /// still reports them.
    pub last: StepLog,
    /// Learning-rate multiplier (halved at each roll-back).
    pub lr_scale: f32,
    good: Option<(SdfField, Optimizers)>,
    pub(crate) sources: crate::multiview::SourceViews,
    /// Training camera centres, normalised frame (n × 3).
    camera_points: Vec<f32>,
    /// Training frames with a depth map or normals (`+mono` draws its groups from them).
    pub(crate) mono_frames: Vec<usize>,
    /// The plane sweep's surface points (normalised frame, n × 3; empty while
    /// `sweep_points.weight` is 0).
    pub(crate) sweep_points: Vec<f32>,
    /// Their cells (`sweep_points.override_cell`), where L_σ does not hold the prior's
    /// empty space.
    sweep_cells: crate::sweep::Cells,
    /// The room's frame the Manhattan term aligns plain surfaces with, read from the prior
    /// (`None` when the term is off, there is no prior, or it shows no such frame).
    pub(crate) manhattan_frame: Option<crate::losses::manhattan::Frame>,
}

/// The weights of a step's scheduled terms.
struct StepWeights {
    sigma: f32,
    color: f32,
    curvature: f32,
}

impl StepWeights {
    fn at(cfg: &SurfaceConfig, progress: f64) -> Self {
        let curvature = match cfg.curvature_until {
            u if u > 0.0 => cfg.lambda_curvature * (1.0 - progress / u).max(0.0) as f32,
            _ => cfg.lambda_curvature,
        };
        StepWeights {
            sigma: cfg.prior_weight(cfg.lambda_sigma, progress),
            color: cfg.prior_weight(cfg.lambda_color, progress),
            curvature,
        }
    }
}

/// The losses of the terms on SDF values at points.
#[derive(Default)]
struct PointLosses {
    eikonal: f32,
    curvature: f32,
    manhattan: f32,
    camera_free_space: f32,
    sweep_points: f32,
    crossing_depth: f32,
}

/// Radius of the initial sphere. For an inverted sphere (cameras inside) it must hold every
/// camera: a camera outside it starts inside the solid, and its rays leave the surface
/// there, which NeuS renders transparent, so the sheet around the camera is never
/// removed (on 7scenes-50 the cameras lie at 0.94–1.0 of the normalised box, outside
/// the preset's 0.9, and the mesh was a shell over the cameras). So the preset's radius
/// grows to 1.2 × the farthest camera's distance + 0.1 (the one-layer network is a sphere only
/// to ~20 % of the radius in some directions; capped at the box's corner, √3).
fn initial_radius(scene: &Scene, config: &SurfaceConfig) -> f32 {
    if !config.inverted {
        return config.init_radius;
    }
    let farthest =
        scene.frames.iter().map(|f| scene.normalization.to_normalized(f.pose.center()).length()).fold(0.0, f64::max);
    config.init_radius.max(((1.2 * farthest + 0.1) as f32).min(3f32.sqrt()))
}

impl<'a> Trainer<'a> {
    pub fn new(
        scene: &'a Scene,
        config: SurfaceConfig,
        prior: Option<&'a Prior>,
        seed: u64,
    ) -> Result<Self, TrainError> {
        config.validate().map_err(TrainError::Invalid)?;
        geom::MemoryBudget::get().and_then(|b| config.check_memory(&b)).map_err(TrainError::Invalid)?;
        let sampler = RaySampler::new(scene)?;
        let b = scene.normalization.box_to_normalized(&scene.bounds);
        let bbox = Aabb32::from_aabb(&b);
        let mut fc = FieldConfig {
            init_radius: initial_radius(scene, &config),
            inverted: config.inverted,
            environment_degree: config.background.learned_for(scene).then_some(config.background_degree),
            ..FieldConfig::for_kind(config.field)
        };
        if config.field == crate::field::FieldKind::Grid {
            fc.grid.log2_table_size = config.grid_log2_size;
        }
        let mut field = SdfField::new(fc, bbox.min, bbox.max, seed);
        // A learned background starts from the prior's, where it learned one of the same degree.
        if let (Some(e), Some(pe)) = (&mut field.environment, prior.and_then(|p| p.field.environment.as_ref())) {
            if pe.degree == e.degree {
                e.coeffs.clone_from(&pe.coeffs);
            }
        }
        let opt = Optimizers::new(&field, &config, 0, 1.0);
        let good = Some((field.clone(), opt.clone()));
        let poses: Vec<geom::Pose> = scene.frames.iter().map(|f| f.pose).collect();
        let sources = crate::multiview::SourceViews::new(&poses, sampler.train_frames(), config.multiview.k, 60.0);
        let camera_points: Vec<f32> = sampler
            .train_frames()
            .iter()
            .flat_map(|&i| {
                scene.normalization.to_normalized(scene.frames[i].pose.center()).to_array().map(|v| v as f32)
            })
            .collect();
        let mono_frames: Vec<usize> = sampler
            .train_frames()
            .iter()
            .copied()
            .filter(|&i| matches!(scene.depths.get(i), Some(Some(_))) || matches!(scene.normals.get(i), Some(Some(_))))
            .collect();
        if config.mono.enabled && mono_frames.is_empty() {
            return Err(TrainError::Invalid(
                "mono: no training frame has a depth map or normals (monocular cues, e.g. MonoSDF's *_depth.npy and *_normal.npy)".into(),
            ));
        }
        let sweep_points = if config.sweep_points.weight > 0.0 {
            crate::sweep::sweep_points(scene, &sampler, &config.sweep_points, &bbox)?
        } else {
            Vec::new()
        };
        let sweep_cells = crate::sweep::Cells::new(&sweep_points, config.sweep_points.override_cell);
        let manhattan_frame = prior
            .filter(|_| config.lambda_manhattan > 0.0)
            .and_then(|p| crate::losses::manhattan::frame_from_prior(p, &sampler, &bbox));
        Ok(Trainer {
            manhattan_frame,
            sweep_cells,
            sweep_points,
            mono_frames,
            camera_points,
            sources,
            opt,
            field,
            sampler,
            prior,
            bbox,
            step: 0,
            rng: Rng::new(seed ^ 0x5DF),
            background: RenderOptions::background_of(scene.background),
            rays_done: 0,
            ledger: Default::default(),
            last: StepLog::default(),
            lr_scale: 1.0,
            good,
            config,
        })
    }

    pub fn scene(&self) -> &'a Scene {
        self.sampler.scene()
    }

    /// The frame the Manhattan term aligns plain surfaces with, when it is on and the
    /// prior shows one.
    pub fn manhattan_frame(&self) -> Option<&crate::losses::manhattan::Frame> {
        self.manhattan_frame.as_ref()
    }

    /// How many points the plane sweep found (`sweep_points`; 0 when the term is off).
    pub fn sweep_point_count(&self) -> usize {
        self.sweep_points.len() / 3
    }

    pub(crate) fn progress(&self) -> f64 {
        self.step as f64 / self.config.iterations.max(1) as f64
    }

    fn set_active_levels(&mut self) {
        let total = self.field.config.grid.levels;
        let init = self.config.initial_levels.clamp(1, total);
        let f = if self.config.coarse_to_fine_until > 0.0 {
            (self.progress() / self.config.coarse_to_fine_until).min(1.0)
        } else {
            1.0
        };
        if let Some(g) = self.field.encoder.as_grid_mut() {
            g.active_levels = init + ((total - init) as f64 * f).round() as usize;
        }
    }

    /// Finite-difference step: one cell of the hash grid's finest active level; for the
    /// MLP field 1/1024 of the box (its SDF is smooth at that scale: the highest encoding
    /// frequency, 2⁵ rad per unit, has a period of 0.2).
    pub(crate) fn fd_step(&self) -> f32 {
        let ext = (0..3).map(|a| self.bbox.max[a] - self.bbox.min[a]).fold(0.0f32, f32::max);
        match self.field.encoder.as_grid() {
            Some(g) => ext / g.resolutions[g.active_levels.max(1) - 1] as f32,
            None => ext / 1024.0,
        }
    }

    /// The SDF at the MLP's effective weights `w`, with the step's central-difference step.
    fn sdf_at<'s>(&'s self, w: &'s [f32]) -> SdfAt<'s> {
        SdfAt { field: &self.field, w, h: self.fd_step() }
    }

    /// One training step.
    pub fn train_step(&mut self) -> Result<StepLog, TrainError> {
        self.set_active_levels();
        let mut rng = Rng::from_state(self.rng.state());
        let batch = self.draw_batch(&mut rng)?;
        self.rng = rng;
        let rays = &batch.rays;
        let (ends, ts) = self.ray_points(&rays.origins, &rays.directions, &batch.jitter);
        let samples = Samples::new(rays, ends, ts);
        let lam = StepWeights::at(&self.config, self.progress());
        let sections = Sections {
            pos: &samples.pos,
            ts: &samples.ts,
            first: &samples.sec_first,
            ray_of_point: &samples.ray_of_point,
            dirs: &rays.directions,
        };
        let thresholds = Thresholds {
            occupied: self.config.sigma_occupied_alpha,
            empty: self.config.sigma_empty_alpha,
            released: &self.sweep_cells,
        };
        let targets = prior_density::targets(self.prior, &sections, &thresholds, lam.sigma, lam.color);
        let w_sdf = self.field.sdf_mlp.effective_weights();
        let w_col = self.field.color_mlp.effective_weights();
        let sdf = self.sdf_at(&w_sdf);
        let parts = self.render_chunks(&batch, &samples, &targets, &lam, &sdf, &w_col);
        let mut points = PointSum::new(&sdf);
        let losses = self.point_terms(&mut points, &sdf, &batch, &samples, &parts, &lam);
        let log = self.apply_step(&batch, samples, &targets, &lam, parts, points, losses);
        Ok(log)
    }

    /// The rendering pass over the step's chunks of rays ([`chunk`]).
    fn render_chunks(
        &self,
        batch: &StepBatch,
        samples: &Samples,
        targets: &PriorTargets,
        lam: &StepWeights,
        sdf: &SdfAt,
        w_col: &[f32],
    ) -> Vec<Chunk> {
        let cfg = &self.config;
        let (rays, mc) = (&batch.rays, &cfg.mono);
        let p2 = StepBatch::patch_rays(self);
        let n_sensor = batch.sensor_targets.iter().filter(|t| t.is_some()).count();
        let sensor =
            SensorDepth { targets: &batch.sensor_targets, weight: cfg.sensor_depth.weight / n_sensor.max(1) as f32 };
        let mono = &batch.mono_targets;
        let mono_depth = MonoDepth {
            first: batch.mono.start,
            cues: &mono.depth,
            z_scales: &rays.z_scales,
            weight: mc.depth_weight / mono.depth_groups.max(1) as f32,
        };
        // `+mono` normals: the central-difference SDF gradient at every section of the
        // groups' rays (forward only; the backward follows the rendering).
        let mono_sec0 = samples.sec_off[batch.mono.start];
        let mono_g: Vec<f32> = if mono.normal_rays > 0 && mc.normal_weight > 0.0 {
            let pts: Vec<f32> = samples.sec_first[mono_sec0..]
                .iter()
                .flat_map(|&e| samples.pos[e * 3..e * 3 + 3].iter().copied())
                .collect();
            sdf.fd_gradients(&crate::field::central_difference_probes(&pts, sdf.h))
        } else {
            Vec::new()
        };
        let scene = self.scene();
        let plain: Vec<bool> = if self.manhattan_frame.is_some() {
            prior::config::textured_rays(&scene.images, rays).into_iter().map(|t| !t).collect()
        } else {
            Vec::new()
        };
        let rotation = |k: usize| scene.frames[rays.frames[k] as usize].pose.rotation.as_mat3();
        let (n_sup, n_occ) = targets.counts();
        let inputs = ChunkInputs {
            field: &self.field,
            rays,
            samples,
            w_sdf: sdf.w,
            w_col,
            s: self.field.s(),
            opts: RenderOptions::default().with_background(self.background),
            lam_curvature: lam.curvature,
            pick: &batch.eikonal_pick,
            plain: &plain,
            prior: targets,
            lam_sigma: lam.sigma,
            lam_color: lam.color,
            n_sup,
            n_occ,
            depth_terms: [
                Some(&sensor as &dyn RayTerm),
                (mc.depth_weight > 0.0).then_some(&mono_depth as &dyn RayTerm),
            ],
            normals: (!mono_g.is_empty()).then(|| ChunkNormals {
                first: batch.mono.start,
                cues: &mono.normal,
                sec_off: &samples.sec_off,
                first_section: mono_sec0,
                gradients: &mono_g,
                rotation: &rotation,
                weight: mc.normal_weight / mono.normal_rays.max(1) as f32,
            }),
        };
        let (n_plain, n_mono0, n_rays) = (batch.patches.start, batch.patches.end, rays.len());
        let per = (RAY_CHUNK / p2.max(1)).max(1) * p2.max(1);
        let chunks: Vec<(usize, usize)> = (0..n_plain)
            .step_by(RAY_CHUNK)
            .map(|a| (a, (a + RAY_CHUNK).min(n_plain)))
            .chain((n_plain..n_mono0).step_by(per).map(|a| (a, (a + per).min(n_mono0))))
            .chain(
                (n_mono0..n_rays).step_by(mc.rays_per_group.max(1)).map(|a| (a, (a + mc.rays_per_group).min(n_rays))),
            )
            .collect();
        chunks.par_iter().map_init(FieldWs::default, |ws, &(ra, rb)| inputs.run(ws, ra, rb)).collect()
    }

    /// The terms on SDF values at points, in the order their gradients are summed.
    fn point_terms(
        &self,
        points: &mut PointSum,
        sdf: &SdfAt,
        batch: &StepBatch,
        samples: &Samples,
        parts: &[Chunk],
        lam: &StepWeights,
    ) -> PointLosses {
        let cfg = &self.config;
        let mut out = PointLosses::default();
        // Eikonal: one random point per ray and one random point of the box per ray.
        let (ends, pos) = (&samples.ends, &samples.pos);
        let mut eik_pts = Vec::with_capacity(batch.rays.len() * 6);
        for r in 0..batch.rays.len() {
            let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
            if b > a {
                let i = a + ((batch.eikonal_pick[r] * (b - a) as f32) as usize).min(b - a - 1);
                eik_pts.extend_from_slice(&pos[i * 3..i * 3 + 3]);
            }
            for a in 0..3 {
                eik_pts.push(self.bbox.min[a] + batch.eikonal_box[r * 3 + a] * (self.bbox.max[a] - self.bbox.min[a]));
            }
        }
        out.eikonal = points.evaluate(sdf, &Eikonal { points: &eik_pts, weight: cfg.lambda_eikonal }).0;
        let surface: Vec<f32> = parts.iter().flat_map(|p| p.surface_points.iter().copied()).collect();
        if lam.curvature > 0.0 && !surface.is_empty() {
            out.curvature = points.evaluate(sdf, &Curvature { points: &surface, weight: lam.curvature }).0;
        }
        let plain: Vec<f32> = parts.iter().flat_map(|p| p.plain_points.iter().copied()).collect();
        if let Some(frame) = &self.manhattan_frame {
            let term = Manhattan { points: &plain, frame, weight: cfg.lambda_manhattan };
            out.manhattan = points.evaluate(sdf, &term).0;
        }
        let cameras = CameraFreeSpace {
            cameras: &self.camera_points,
            weight: cfg.camera_free_space,
            margin: crate::config::CAMERA_FREE_SPACE_MARGIN,
        };
        out.camera_free_space = points.evaluate(sdf, &cameras).0;
        let sp = &cfg.sweep_points;
        let sweep =
            SweepPoints { points: &self.sweep_points, pick: &batch.sweep_pick, weight: sp.weight, margin: sp.margin };
        out.sweep_points = points.evaluate(sdf, &sweep).0;
        let crossing =
            CrossingDepth { patches: &batch.crossing_patches, drawn: batch.patch_cos.len(), weight: cfg.depth.weight };
        out.crossing_depth = points.evaluate(sdf, &crossing).0;
        // `+mono` normals: the backward through the central differences, at the sections
        // that carried rendering weight.
        let mono_d_g: Vec<(usize, [f32; 3])> = parts.iter().flat_map(|p| p.mono_d_g.iter().copied()).collect();
        if !mono_d_g.is_empty() {
            let mono_sec0 = samples.sec_off[batch.mono.start];
            let pts: Vec<f32> = mono_d_g
                .iter()
                .flat_map(|&(j, _)| {
                    let e = samples.sec_first[mono_sec0 + j];
                    [pos[e * 3], pos[e * 3 + 1], pos[e * 3 + 2]]
                })
                .collect();
            let probes = crate::field::central_difference_probes(&pts, sdf.h);
            let pass = sdf.probe_pass(&probes, |i, _, _| (mono_d_g[i].1, 0.0));
            points.add(PointGrads { loss: 0.0, positions: probes, d_feat: pass.d_feat, g_mlp: pass.g_mlp, count: 0 });
        }
        out
    }

    /// Reduces the chunks' and the point terms' gradients, writes the step's log and, when
    /// everything is finite, updates the parameters (else rolls back).
    #[allow(clippy::too_many_arguments)]
    fn apply_step(
        &mut self,
        batch: &StepBatch,
        samples: Samples,
        targets: &PriorTargets,
        lam: &StepWeights,
        parts: Vec<Chunk>,
        points: PointSum,
        pl: PointLosses,
    ) -> StepLog {
        let cfg = self.config.clone();
        let n_rays = batch.rays.len();
        let env_len = Environment::param_count(self.field.environment.as_ref());
        let fd_dim = self.field.encoder.output_dim();
        let mut g_sdf = points.g_mlp;
        let mut g_col = vec![0.0f32; self.field.color_mlp.grad_len()];
        let mut g_env = vec![0.0f32; env_len];
        let (mut col, mut sig, mut pcol, mut dls, mut mnor) = (color::ColorSums::default(), 0.0, 0.0, 0.0, 0.0f64);
        let mut depth_sums = [0.0f64; 2];
        let mut d_feat = Vec::with_capacity(samples.pos.len() / 3 * fd_dim + points.d_feat.len());
        for p in parts {
            engine::parallel::add_assign(&mut g_sdf, &p.g_sdf);
            engine::parallel::add_assign(&mut g_col, &p.g_col);
            engine::parallel::add_assign(&mut g_env, &p.g_env);
            col.l1 += p.color.l1;
            col.sse += p.color.sse;
            sig += p.sigma;
            pcol += p.prior_color;
            dls += p.d_log_s;
            for (s, v) in depth_sums.iter_mut().zip(p.depth_terms) {
                *s += v;
            }
            mnor += p.mono_normal;
            d_feat.extend(p.d_feat);
        }
        d_feat.extend(points.d_feat);
        let mut all_pos = samples.pos;
        all_pos.extend(points.positions);
        let mut g_grid = vec![0.0f32; self.field.encoder.params().len()];
        self.field.grid_backward(&all_pos, &d_feat, &mut g_grid);
        let g_sdf_p = self.field.sdf_mlp.param_gradient(&g_sdf);
        let g_col_p = self.field.color_mlp.param_gradient(&g_col);
        let (n_sup, n_occ) = targets.counts();
        let mono = &batch.mono_targets;
        let n_sensor = batch.sensor_targets.iter().filter(|t| t.is_some()).count();
        let rgb = (col.l1 / (3 * n_rays.max(1)) as f64) as f32;
        let sigma = (sig / n_sup as f64) as f32;
        let color = (pcol / (3.0 * n_occ as f64)) as f32;
        let depth = pl.crossing_depth;
        let sensor_depth = (depth_sums[0] / n_sensor.max(1) as f64) as f32;
        let mono_depth = (depth_sums[1] / mono.depth_groups.max(1) as f64) as f32;
        let mono_normal = (mnor / mono.normal_rays.max(1) as f64) as f32;
        let mc = &cfg.mono;
        let loss = rgb
            + lam.sigma * sigma
            + lam.color * color
            + cfg.lambda_eikonal * pl.eikonal
            + lam.curvature * pl.curvature
            + cfg.lambda_manhattan * pl.manhattan
            + cfg.depth.weight * depth
            + cfg.sensor_depth.weight * sensor_depth
            + cfg.camera_free_space * pl.camera_free_space
            + cfg.sweep_points.weight * pl.sweep_points
            + mc.depth_weight * mono_depth
            + mc.normal_weight * mono_normal;
        let finite = loss.is_finite()
            && dls.is_finite()
            && g_grid.iter().chain(&g_sdf_p).chain(&g_col_p).chain(&g_env).all(|v| v.is_finite());
        let mut log = StepLog {
            step: self.step + 1,
            loss,
            rgb,
            psnr: render::losses::psnr((col.sse / (3 * n_rays.max(1)) as f64) as f32),
            sigma,
            color,
            eikonal: pl.eikonal,
            curvature: pl.curvature,
            manhattan: pl.manhattan,
            lambda_sigma: lam.sigma,
            lambda_color: lam.color,
            s: self.field.s(),
            rolled_back: false,
            multiview_rays: batch.multiview.len(),
            multiview_candidates: batch.multiview_candidates,
            depth,
            depth_patches: batch.patch_cos.iter().filter(|c| c.is_some()).count(),
            sensor_depth,
            sensor_depth_rays: n_sensor,
            camera_free_space: pl.camera_free_space,
            sweep_points: pl.sweep_points,
            sweep_points_total: self.sweep_points.len() / 3,
            mono_depth,
            mono_normal,
            mono_rays: batch.mono.len(),
        };
        if !finite {
            self.roll_back();
            log.rolled_back = true;
            self.step += 1;
            return log;
        }
        let progress = self.progress();
        let f = &mut self.field;
        let o = &mut self.opt;
        o.grid.step(f.encoder.params_mut(), &g_grid);
        if let Some(e) = &mut f.environment {
            o.background.step(&mut e.coeffs, &g_env);
        }
        o.sdf_mlp.step(&mut f.sdf_mlp.params, &g_sdf_p);
        o.color_mlp.step(&mut f.color_mlp.params, &g_col_p);
        let mut ls = [f.log_s];
        o.log_s.step(&mut ls, &[dls as f32]);
        f.log_s = ls[0].clamp(0.0, 12.0);
        if cfg.s_floor_final > 0.0 {
            let s0 = f.config.init_s.max(1e-3).ln();
            let floor = s0 + (cfg.s_floor_final.max(1e-3).ln() - s0) * progress as f32;
            f.log_s = f.log_s.max(floor.min(12.0));
        }
        self.step += 1;
        self.rays_done += n_rays as u64;
        if self.step.is_multiple_of(GOOD_EVERY) {
            self.good = Some((self.field.clone(), self.opt.clone()));
        }
        log
    }

    fn roll_back(&mut self) {
        self.lr_scale *= 0.5;
        if let Some((f, o)) = self.good.clone() {
            self.field = f;
            self.opt = o;
        }
        // The restored optimisers carry the rates of their time: scale them to the new rate.
        let fresh = Optimizers::new(&self.field, &self.config, 0, self.lr_scale);
        for (o, f) in self.opt.groups_mut().into_iter().zip(fresh.to_array()) {
            o.lr = f.lr;
        }
    }
}
