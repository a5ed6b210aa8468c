//! Training the prior (paper §3.1, DESIGN §2.1): MSE on pixel colour over random rays of
//! the training views, TensoRF's schedule as fractions of the run — log-linear resolution
//! growth, occupancy (alpha) mask updates with the box shrunk to the occupied region at the
//! first, empty-space skipping with that mask, L1 on the density and total variation on
//! the planes, exponential learning-rate decay — and checkpoints that resume exactly.
//!
//! One step: draw rays → march them through the box (skipping empty cells) → in parallel
//! chunks of rays: densities at every sample, rendering weights, appearance and colour only
//! at samples whose weight is significant, volume rendering, loss, rendering backward,
//! field backward (basis and MLP gradients per chunk, per-sample feature gradients) →
//! scatter the feature gradients into the tensors for the sub-batch → add the
//! regularisers → Adam on the four parameter groups. Samples are processed in sub-batches
//! of at most [`SUB_BATCH_SAMPLES`] so the per-sample buffers stay small.

mod chunk;
mod schedule;
mod state;

pub use state::FrameRender;

use crate::config::{resolution_for, PriorConfig, APP_FEATURES, DENSITY_SHIFT, DISTANCE_SCALE};
use crate::field::{FieldConfig, FieldGrads, FieldWorkspace, RadianceField};
use crate::regularizers;
use chunk::{ChunkGrads, ChunkTerms};
use data::Scene;
use engine::checkpoint::CheckpointError;
use engine::{Adam, AdamConfig, Schedule};
use rayon::prelude::*;
use render::environment::{self, Environment};
use render::{grid_step, Aabb32, OccupancyGrid, RayBatch, RaySampler, RenderOptions, Rng, StepSampler};

/// Samples per sub-batch (the per-sample gradient buffers hold 3·(C_σ + C_c) floats each).
pub const SUB_BATCH_SAMPLES: usize = 1 << 16;
/// Rays per parallel task.
const RAY_CHUNK: usize = 64;
/// Samples whose rendering weight is at most this get no appearance evaluation.
pub const WEIGHT_THRESHOLD: f32 = 1e-4;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Render(#[from] render::RenderError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{0}")]
    Invalid(String),
}

/// Figures of one step.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StepLog {
    pub step: usize,
    pub loss: f32,
    pub psnr: f32,
    pub samples: usize,
    pub l1: f32,
    /// Opacity gathered ahead of the textured rays' surfaces (`free_space_weight`), its
    /// weighted mean over the batch's rays.
    pub free_space: f32,
    /// Rays given a cut by the plane sweep.
    pub stereo_rays: usize,
    /// Depth supervision: mean L1 between rendered and measured depth (normalised units)
    /// over the rays with a depth, and how many had one.
    pub depth: f32,
    pub depth_rays: usize,
}

/// The prior's training state.
pub struct Trainer<'a> {
    pub config: PriorConfig,
    pub field: RadianceField,
    opt: Optimizers,
    sampler: RaySampler<'a>,
    pub occupancy: Option<OccupancyGrid>,
    pub step: usize,
    upsamples_done: usize,
    masks_done: usize,
    rng: Rng,
    pub march_step: f32,
    background: [f32; 3],
    /// Rays processed since this trainer was created (for the rate).
    pub rays_done: u64,
    /// The run's figures so far, kept in the checkpoint (updated by the caller before
    /// each save; see [`engine::checkpoint::RunLedger`]).
    pub ledger: engine::checkpoint::RunLedger,
    /// The plane sweep giving the free-space cuts.
    stereo: Option<crate::stereo::Stereo>,
    /// Where the sweep has found textured surfaces so far, which the carving spares.
    protected: Option<crate::terms::Protected>,
}

fn bbox32(b: &geom::Aabb) -> Aabb32 {
    Aabb32::from_aabb(b)
}

/// The optimiser's parameter groups, each with its own Adam state and learning rate.
#[derive(Clone)]
pub struct Optimizers {
    pub density: Adam,
    pub appearance: Adam,
    pub basis: Adam,
    pub mlp: Adam,
    /// The learned background's coefficients (empty when it is fixed).
    pub background: Adam,
}

impl Optimizers {
    /// Fresh groups for `field` at `step` of a run with `cfg` (exponential decay).
    fn new(field: &RadianceField, cfg: &PriorConfig, step: usize) -> Self {
        let schedule = Schedule::Exponential { total: cfg.iterations, final_factor: cfg.lr_final_factor };
        // The tensors' gradients are tiny at the start (σ = softplus(f − 10) has slope
        // ~4.5e-5 there) and shrink as the grid grows: an ε far below them keeps Adam's step
        // scale-free, as instant-ngp does for its grids (1e-15). The MLP keeps PyTorch's 1e-8.
        let grid = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
        let mlp = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-8 };
        let mk = |n: usize, lr: f32, ac: AdamConfig| {
            let mut a = Adam::new(n, lr, schedule, ac);
            a.step = step;
            a
        };
        Optimizers {
            density: mk(field.density.params.len(), cfg.lr_grid, grid),
            appearance: mk(field.appearance.params.len(), cfg.lr_grid, grid),
            basis: mk(field.basis.len(), cfg.lr_mlp, mlp),
            mlp: mk(field.mlp.params.len(), cfg.lr_mlp, mlp),
            background: mk(Environment::param_count(field.environment.as_ref()), environment::LEARNING_RATE, mlp),
        }
    }

    /// The groups in the checkpoint's order (`adam0` … `adam4`).
    fn to_array(&self) -> [Adam; 5] {
        [self.density.clone(), self.appearance.clone(), self.basis.clone(), self.mlp.clone(), self.background.clone()]
    }

    fn from_array([density, appearance, basis, mlp, background]: [Adam; 5]) -> Self {
        Optimizers { density, appearance, basis, mlp, background }
    }
}

impl<'a> Trainer<'a> {
    /// A fresh trainer over the scene's region of interest (normalised frame).
    pub fn new(scene: &'a Scene, config: PriorConfig, seed: u64) -> Result<Self, TrainError> {
        config.validate().map_err(TrainError::Invalid)?;
        geom::MemoryBudget::get().and_then(|b| config.check_memory(&b)).map_err(TrainError::Invalid)?;
        let sampler = RaySampler::new(scene)?;
        let bbox = scene.normalization.box_to_normalized(&scene.bounds);
        let res = resolution_for(config.voxels_init, bbox.extent().to_array());
        let fc = FieldConfig {
            resolution: res,
            density_components: config.density_components,
            appearance_components: config.appearance_components,
            app_features: APP_FEATURES,
            mlp_hidden: config.mlp_hidden,
            density_shift: DENSITY_SHIFT,
            distance_scale: DISTANCE_SCALE,
            environment_degree: config.learns_background(scene).then_some(render::environment::DEFAULT_DEGREE),
            ..FieldConfig::default()
        };
        let mut field = RadianceField::new(fc, bbox, seed);
        let background = RenderOptions::background_of(scene.background);
        if let Some(e) = &mut field.environment {
            // Until `background_from` the learned background holds the fixed colour.
            *e = Environment::uniform(e.degree, background);
        }
        let opt = Optimizers::new(&field, &config, 0);
        let march_step = grid_step(&bbox32(&bbox), res.map(|r| r as u32), config.step_ratio);
        let stereo = (config.free_space_weight > 0.0)
            .then(|| crate::stereo::Stereo::new(scene, config.free_space_min_ncc, 2.0 * config.free_space_margin));
        let protected = match config.free_space_weight > 0.0 && config.free_space_protect > 0.0 {
            true => {
                let b = bbox32(&field.bbox);
                Some(crate::terms::Protected::new(b.min, b.max, config.free_space_protect)?)
            }
            false => None,
        };
        Ok(Trainer {
            protected,
            field,
            opt,
            sampler,
            occupancy: None,
            step: 0,
            upsamples_done: 0,
            masks_done: 0,
            rng: Rng::new(seed ^ 0xA11CE),
            march_step,
            background,
            rays_done: 0,
            ledger: Default::default(),
            stereo,
            config,
        })
    }

    /// Share of the box the free-space term spares so far (`free_space_protect`; `None`
    /// when it carves everywhere or not at all).
    pub fn protected_share(&self) -> Option<f64> {
        self.protected.as_ref().map(|p| p.share())
    }

    /// The background colours (n × 3) of rays `ra..rb`: the learned ones, or the fixed.
    fn backgrounds(&self, rays: &RayBatch, ra: usize, rb: usize) -> Vec<f32> {
        match &self.field.environment {
            Some(e) => e.eval(&rays.directions[ra * 3..rb * 3]),
            None => (ra..rb).flat_map(|_| self.background).collect(),
        }
    }

    /// Whether this step's training rays see a random background
    /// ([`render::BackgroundModel::random_for`]), from `random_background_from` on.
    fn random_background_now(&self) -> bool {
        self.config.background.random_for(self.sampler.scene())
            && self.step >= self.config.step_at(self.config.random_background_from)
    }

    /// Per ray `ra..rb` of this step's batch, a random colour (a random background),
    /// a function of the step and the ray alone so that a resumed run draws the same.
    fn random_backgrounds(&self, ra: usize, rb: usize) -> Vec<f32> {
        (ra..rb)
            .flat_map(|r| {
                let mut g = Rng::new(((self.step as u64) << 32) ^ r as u64 ^ 0x5EED_BAC6);
                [g.uniform(), g.uniform(), g.uniform()]
            })
            .collect()
    }

    fn render_options(&self) -> RenderOptions {
        RenderOptions::default().with_background(self.background)
    }

    fn step_sampler(&self, jitter: bool) -> Result<StepSampler, TrainError> {
        Ok(StepSampler::new(bbox32(&self.field.bbox), self.march_step, self.config.max_samples_per_ray, jitter)?)
    }

    fn march(&self, rays: &RayBatch, jitter: bool, rng: &mut Rng) -> Result<render::Samples, TrainError> {
        let ss = self.step_sampler(jitter)?;
        let near = 0.0;
        Ok(match &self.occupancy {
            Some(g) => ss.sample_occupied(&rays.origins, &rays.directions, near, f32::MAX, g, rng),
            None => ss.sample(&rays.origins, &rays.directions, near, f32::MAX, rng),
        })
    }

    /// One training step; returns its figures.
    pub fn train_step(&mut self) -> Result<StepLog, TrainError> {
        let cfg = self.config.clone();
        let mut rng = Rng::from_state(self.rng.state());
        let rays = self.sampler.sample(cfg.batch_rays, &mut rng);
        let s = self.march(&rays, true, &mut rng)?;
        self.rng = rng;
        let w = self.field.mlp.effective_weights();
        let mut grads = self.field.zero_grads();
        let n_rays = rays.len();
        let depth_t =
            if cfg.depth_weight > 0.0 { self.sampler.metric_depth_targets(&rays, rays.len()) } else { Vec::new() };
        let depth_w = cfg.depth_weight;
        let free_space_weight = match self.step >= cfg.step_at(cfg.free_space_from) {
            true => cfg.free_space_weight,
            false => 0.0,
        };
        // The carving applies to textured rays, up to the margin before the plane sweep's
        // depth for their pixel (NaN: no convincing depth, not carved).
        let free_cuts: Vec<f32> = match (&self.stereo, free_space_weight > 0.0) {
            (Some(st), true) => {
                let textured = crate::config::textured_rays(&self.sampler.scene().images, &rays);
                let depths = self.stereo_depths(st, &rays, &textured);
                if let Some(p) = &mut self.protected {
                    for (r, t) in depths.iter().enumerate().filter(|(_, t)| t.is_finite()) {
                        let (o, d) = (rays.origin(r), rays.direction(r));
                        p.insert([0, 1, 2].map(|k| o[k] + t * d[k]));
                    }
                }
                depths.iter().map(|t| t - cfg.free_space_margin).collect()
            }
            _ => Vec::new(),
        };
        let n_depth = depth_t.iter().filter(|t| t.is_some()).count();
        // Sub-batches of whole rays holding at most SUB_BATCH_SAMPLES samples.
        let mut sums = [0.0f64; 3]; // squared error, depth L1, free space
        let mut r0 = 0;
        while r0 < n_rays {
            let mut r1 = r0 + 1;
            while r1 < n_rays && (s.offsets[r1 + 1] - s.offsets[r0]) as usize <= SUB_BATCH_SAMPLES {
                r1 += 1;
            }
            let part = self.sub_batch(
                &w,
                &rays,
                &s,
                (r0, r1),
                (&depth_t, n_depth, depth_w),
                (&free_cuts, free_space_weight),
                &mut grads,
            );
            for (a, b) in sums.iter_mut().zip(part) {
                *a += b;
            }
            r0 = r1;
        }
        let [sse, depth_l1, free] = sums;
        let l1_w = if self.masks_done == 0 { cfg.l1_weight_initial } else { cfg.l1_weight_rest };
        let l1 = regularizers::l1(&self.field.density, l1_w, &mut grads.density);
        let mlp_grad = self.field.mlp.param_gradient(&grads.mlp);
        let f = &mut self.field;
        let o = &mut self.opt;
        o.density.step(&mut f.density.params, &grads.density);
        o.appearance.step(&mut f.appearance.params, &grads.appearance);
        o.basis.step(&mut f.basis, &grads.basis);
        o.mlp.step(&mut f.mlp.params, &mlp_grad);
        if let Some(e) = f.environment.as_mut().filter(|_| self.step >= cfg.step_at(cfg.background_from)) {
            o.background.step(&mut e.coeffs, &grads.environment);
        }
        self.step += 1;
        self.rays_done += n_rays as u64;
        self.apply_schedule()?;
        let mse = (sse / (3 * n_rays.max(1)) as f64) as f32;
        let depth = (depth_l1 / n_depth.max(1) as f64) as f32;
        Ok(StepLog {
            step: self.step,
            loss: mse + l1 + free as f32 + depth_w * depth,
            psnr: render::losses::psnr(mse),
            samples: s.len(),
            l1,
            free_space: free as f32,
            stereo_rays: free_cuts.iter().filter(|t| !t.is_nan()).count(),
            depth,
            depth_rays: n_depth,
        })
    }

    /// Per ray of the batch, the depth (ray parameter) the plane sweep finds for its pixel,
    /// or NaN (no convincing depth, or `on` false).
    fn stereo_depths(&self, st: &crate::stereo::Stereo, rays: &RayBatch, on: &[bool]) -> Vec<f32> {
        let bbox = bbox32(&self.field.bbox);
        (0..rays.len())
            .into_par_iter()
            .map(|r| {
                if !on.is_empty() && !on[r] {
                    return f32::NAN;
                }
                let (o, d) = (rays.origin(r), rays.direction(r));
                let Some((_, t_far)) = render::ray_box(o, d, &bbox) else { return f32::NAN };
                st.depth(rays.frames[r] as usize, rays.pixels[r], o, d, t_far).unwrap_or(f32::NAN)
            })
            .collect()
    }

    /// Forward and backward of rays `r0..r1` (`rays.len()` in the batch, `depth` the
    /// batch's depth targets, how many rays have one and their weight, then the plane
    /// sweep's cuts of the free-space term and its weight); adds gradients, returns the
    /// summed squared error, the summed depth L1 and the free-space loss.
    fn sub_batch(
        &self,
        w: &[f32],
        rays: &RayBatch,
        s: &render::Samples,
        (r0, r1): (usize, usize),
        (depth_t, n_depth, depth_w): (&[Option<f32>], usize, f32),
        (free_cuts, free_w): (&[f32], f32),
        grads: &mut FieldGrads,
    ) -> [f64; 3] {
        let n_total = rays.len();
        let dc = 3 * self.field.config.density_components;
        let base = s.offsets[r0] as usize;
        let m = s.offsets[r1] as usize - base;
        let inv = 2.0 / (3 * n_total) as f32;
        if m == 0 {
            // Rays that miss the box or the occupied cells still see the background.
            let bg = match self.random_background_now() {
                true => self.random_backgrounds(r0, r1),
                false => self.backgrounds(rays, r0, r1),
            };
            let target = &rays.colors[r0 * 3..r1 * 3];
            let sse = bg.iter().zip(target).map(|(b, c)| ((b - c) as f64).powi(2)).sum();
            if let Some(e) = &self.field.environment {
                let d: Vec<f32> = bg.iter().zip(target).map(|(b, c)| inv * (b - c)).collect();
                e.backward(&rays.directions[r0 * 3..r1 * 3], &bg, &d, &mut grads.environment);
            }
            return [sse, 0.0, 0.0];
        }
        let mut d_dens = vec![0.0f32; m * dc];
        // Split the per-sample buffer at ray-chunk boundaries so tasks own disjoint slices.
        let mut tasks = Vec::new();
        let mut rest_d = d_dens.as_mut_slice();
        let mut ra = r0;
        while ra < r1 {
            let rb = (ra + RAY_CHUNK).min(r1);
            let len = (s.offsets[rb] - s.offsets[ra]) as usize;
            let (a, b) = std::mem::take(&mut rest_d).split_at_mut(len * dc);
            tasks.push((ra, rb, a));
            rest_d = b;
            ra = rb;
        }
        let parts: Vec<ChunkGrads> = tasks
            .into_par_iter()
            .map_init(FieldWorkspace::default, |ws, (ra, rb, dd)| {
                let target = &rays.colors[ra * 3..rb * 3];
                self.chunk(
                    w,
                    rays,
                    s,
                    ra,
                    rb,
                    ws,
                    |color, dcol| {
                        let mut sse = 0.0f64;
                        for k in 0..dcol.len() {
                            let e = color[k] - target[k];
                            sse += (e as f64) * (e as f64);
                            dcol[k] = inv * e;
                        }
                        sse
                    },
                    Some(ChunkTerms {
                        d_dens: dd,
                        depth: depth_w / n_depth.max(1) as f32,
                        depth_targets: depth_t.get(ra..rb).unwrap_or(&[]),
                        free_space: free_w / n_total as f32,
                        free_space_cuts: free_cuts.get(ra..rb).unwrap_or(&[]),
                        protected: match (&self.protected, free_cuts.is_empty()) {
                            (Some(p), false) => {
                                let (a, b) = (s.offsets[ra] as usize, s.offsets[rb] as usize);
                                p.contains(&s.positions[a * 3..b * 3])
                            }
                            _ => Vec::new(),
                        },
                    }),
                )
            })
            .collect();
        let mut sums = [0.0f64; 3];
        let (mut unit_app, mut d_app) = (Vec::new(), Vec::new());
        for p in parts {
            let g = p.grads.expect("training chunks return gradients");
            engine::parallel::add_assign(&mut grads.basis, &g.basis);
            engine::parallel::add_assign(&mut grads.mlp, &g.mlp);
            engine::parallel::add_assign(&mut grads.environment, &g.environment);
            for (a, b) in sums.iter_mut().zip([p.sse, p.depth_l1, p.free]) {
                *a += b;
            }
            unit_app.extend(p.unit_app);
            d_app.extend(p.d_app);
        }
        let mut unit = vec![0.0f32; m * 3];
        self.field.to_unit(&s.positions[base * 3..(base + m) * 3], &mut unit);
        self.field.backward_tables_split(&unit, &d_dens, &unit_app, &d_app, grads);
        sums
    }
}
