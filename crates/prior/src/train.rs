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

use crate::config::{resolution_for, FreeSpaceCut, PriorConfig};
use crate::field::{FieldConfig, FieldGrads, FieldWorkspace, RadianceField};
use crate::frozen::Prior;
use crate::regularizers;
use data::Scene;
use engine::checkpoint::{CheckpointError, Tensors};
use engine::{Adam, AdamConfig, Schedule};
use rayon::prelude::*;
use render::environment::{self, Environment};
use render::volume::{render_density, render_density_backward};
use render::{grid_step, Aabb32, OccupancyGrid, RayBatch, RaySampler, RenderGrads, RenderOptions, Rng, StepSampler};
use std::path::Path;

/// Samples per sub-batch (the per-sample gradient buffers hold 3·(C_σ + C_c) floats each).
pub const SUB_BATCH_SAMPLES: usize = 1 << 16;
/// Rays per parallel task.
const RAY_CHUNK: usize = 64;
/// Samples whose rendering weight is at most this get no appearance evaluation.
pub const WEIGHT_THRESHOLD: f32 = 1e-4;

/// What one chunk of rays produced.
struct ChunkGrads {
    sse: f64,
    /// Distortion loss of the chunk (weighted, mean over the batch's rays).
    dist: f64,
    /// Summed |Σ w t − t_measured| of the chunk's rays with a depth.
    depth_l1: f64,
    /// Free-space loss of the chunk (weighted, mean over the batch's rays).
    free: f64,
    out: Option<render::RenderOutput>,
    grads: Option<FieldGrads>,
    unit_app: Vec<f32>,
    d_app: Vec<f32>,
}

/// The terms a training chunk adds to the colour loss, with their weights already divided
/// by the number of rays they are averaged over.
struct ChunkTerms<'s> {
    /// Per-sample gradient of the density features, filled by the chunk.
    d_dens: &'s mut [f32],
    distortion: f32,
    random_background: bool,
    depth: f32,
    /// Distance from the target within which the depth term does not pull (0: plain L1).
    depth_band: f32,
    /// Measured depth of rays `ra..rb` as ray parameters (empty: none).
    depth_targets: &'s [Option<f32>],
    /// Which of rays `ra..rb` the distortion loss applies to (empty: all).
    distortion_rays: &'s [bool],
    /// Weight of the free space ahead of the surface and the rays it applies to (empty: all).
    free_space: f32,
    free_space_rays: &'s [bool],
    /// Per ray of `ra..rb`, where its carving stops (`free_space_cut = "stereo"`; NaN: not
    /// carved; empty: at the ray's largest weight).
    free_space_cuts: &'s [f32],
}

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
    pub tv: f32,
    pub distortion: f32,
    /// Opacity gathered ahead of the textured rays' surfaces (`free_space_weight`), its
    /// weighted mean over the batch's rays.
    pub free_space: f32,
    /// Rays given a cut by the plane sweep (`free_space_cut = "stereo"`).
    pub stereo_rays: usize,
    /// Depth supervision: mean L1 between rendered and measured depth (normalised units;
    /// with `stereo_depth_weight` the sweep's depth, beyond the margin) over the rays with
    /// a depth, and how many had one.
    pub depth: f32,
    pub depth_rays: usize,
}

/// The prior's training state.
pub struct Trainer<'a> {
    pub config: PriorConfig,
    pub field: RadianceField,
    /// Tensors (density, appearance), basis, MLP, learned background (empty when fixed).
    opt: [Adam; 5],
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
    /// The plane sweep giving the free-space cuts (`free_space_cut = "stereo"`).
    stereo: Option<crate::stereo::Stereo>,
}

fn bbox32(b: &geom::Aabb) -> Aabb32 {
    Aabb32::from_aabb(b)
}

fn adams(field: &RadianceField, cfg: &PriorConfig, step: usize) -> [Adam; 5] {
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
    [
        mk(field.density.params.len(), cfg.lr_grid, grid),
        mk(field.appearance.params.len(), cfg.lr_grid, grid),
        mk(field.basis.len(), cfg.lr_mlp, mlp),
        mk(field.mlp.params.len(), cfg.lr_mlp, mlp),
        mk(Environment::param_count(field.environment.as_ref()), environment::LEARNING_RATE, mlp),
    ]
}

impl<'a> Trainer<'a> {
    /// A fresh trainer over the scene's region of interest (normalised frame).
    pub fn new(scene: &'a Scene, config: PriorConfig, seed: u64) -> Result<Self, TrainError> {
        config.validate().map_err(TrainError::Invalid)?;
        let sampler = RaySampler::new(scene)?;
        let bbox = scene.normalization.box_to_normalized(&scene.bounds);
        let res = resolution_for(config.voxels_init, bbox.extent().to_array());
        let fc = FieldConfig {
            resolution: res,
            density_components: config.density_components,
            appearance_components: config.appearance_components,
            app_features: config.app_features,
            mlp_hidden: config.mlp_hidden,
            density_shift: config.density_shift,
            distance_scale: config.distance_scale,
            environment_degree: config.learns_background(scene).then_some(config.background_degree),
            ..FieldConfig::default()
        };
        let mut field = RadianceField::new(fc, bbox, seed);
        let background = RenderOptions::background_of(scene.background);
        if let Some(e) = &mut field.environment {
            // Until `background_from` the learned background holds the fixed colour.
            *e = Environment::uniform(e.degree, background);
        }
        let opt = adams(&field, &config, 0);
        let march_step = grid_step(&bbox32(&bbox), res.map(|r| r as u32), config.step_ratio);
        let stereo = (config.free_space_weight > 0.0 && config.free_space_cut == FreeSpaceCut::Stereo)
            .then(|| crate::stereo::Stereo::for_config(scene, &config));
        Ok(Trainer {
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

    /// The background colours (n × 3) of rays `ra..rb`: the learned ones, or the fixed.
    fn backgrounds(&self, rays: &RayBatch, ra: usize, rb: usize) -> Vec<f32> {
        match &self.field.environment {
            Some(e) => e.eval(&rays.directions[ra * 3..rb * 3]),
            None => (ra..rb).flat_map(|_| self.background).collect(),
        }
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
        let mut depth_t =
            if cfg.depth_weight > 0.0 { self.sampler.metric_depth_targets(&rays, rays.len()) } else { Vec::new() };
        let mut depth_w = cfg.depth_weight;
        let mut depth_band = 0.0;
        let textured = |min: f32| -> Vec<bool> {
            let images = &self.sampler.scene().images;
            (0..n_rays)
                .map(|r| {
                    let [c, row] = rays.pixels[r];
                    images[rays.frames[r] as usize].texture_std(c, row) >= min
                })
                .collect()
        };
        let dist_rays = match cfg.distortion_weight > 0.0 && cfg.distortion_min_texture > 0.0 {
            true => textured(cfg.distortion_min_texture),
            false => Vec::new(),
        };
        let free_space_weight = match self.step >= cfg.step_at(cfg.free_space_from) {
            true => cfg.free_space_weight,
            false => 0.0,
        };
        let free_rays = match free_space_weight > 0.0 && cfg.free_space_min_texture > 0.0 {
            true => textured(cfg.free_space_min_texture),
            false => Vec::new(),
        };
        let stereo_t = match (&self.stereo, free_space_weight > 0.0) {
            (Some(st), true) => self.stereo_depths(st, &rays, &free_rays),
            _ => Vec::new(),
        };
        // The carving stops the margin before the sweep's depth (NaN stays NaN: not carved).
        let free_cuts: Vec<f32> = stereo_t.iter().map(|t| t - cfg.free_space_margin).collect();
        // The sweep's depth as a depth target, where the dataset has none of its own; a
        // mean over the batch's rays, as the carving (each answered ray pulls as hard
        // however few the sweep answers).
        if cfg.stereo_depth_weight > 0.0 && !stereo_t.is_empty() && depth_t.iter().all(Option::is_none) {
            depth_t = stereo_t.iter().map(|t| (!t.is_nan()).then_some(*t)).collect();
            let answered = depth_t.iter().filter(|t| t.is_some()).count();
            depth_w = cfg.stereo_depth_weight * answered as f32 / n_rays as f32;
            depth_band = cfg.free_space_margin;
        }
        let n_depth = depth_t.iter().filter(|t| t.is_some()).count();
        // Sub-batches of whole rays holding at most SUB_BATCH_SAMPLES samples.
        let mut sums = [0.0f64; 4]; // squared error, distortion, depth L1, free space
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
                (&depth_t, n_depth, depth_w, depth_band),
                (&dist_rays, &free_rays, &free_cuts, free_space_weight),
                &mut grads,
            );
            for (a, b) in sums.iter_mut().zip(part) {
                *a += b;
            }
            r0 = r1;
        }
        let [sse, dist, depth_l1, free] = sums;
        let l1_w = if self.masks_done == 0 { cfg.l1_weight_initial } else { cfg.l1_weight_rest };
        let l1 = regularizers::l1(&self.field.density, l1_w, &mut grads.density);
        let tv = regularizers::tv(&self.field.density, cfg.tv_weight_density, &mut grads.density)
            + regularizers::tv(&self.field.appearance, cfg.tv_weight_app, &mut grads.appearance);
        let mlp_grad = self.field.mlp.param_gradient(&grads.mlp);
        let f = &mut self.field;
        let [o0, o1, o2, o3, o4] = &mut self.opt;
        o0.step(&mut f.density.params, &grads.density);
        o1.step(&mut f.appearance.params, &grads.appearance);
        o2.step(&mut f.basis, &grads.basis);
        o3.step(&mut f.mlp.params, &mlp_grad);
        if let Some(e) = f.environment.as_mut().filter(|_| self.step >= cfg.step_at(cfg.background_from)) {
            o4.step(&mut e.coeffs, &grads.environment);
        }
        self.step += 1;
        self.rays_done += n_rays as u64;
        self.apply_schedule()?;
        let mse = (sse / (3 * n_rays.max(1)) as f64) as f32;
        let depth = (depth_l1 / n_depth.max(1) as f64) as f32;
        Ok(StepLog {
            step: self.step,
            loss: mse + l1 + tv + dist as f32 + free as f32 + depth_w * depth,
            psnr: render::losses::psnr(mse),
            samples: s.len(),
            l1,
            tv,
            distortion: dist as f32,
            free_space: free as f32,
            stereo_rays: stereo_t.iter().filter(|t| !t.is_nan()).count(),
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
    /// batch's depth targets, how many rays have one, their weight and dead band, then the
    /// rays the distortion and free-space terms apply to, the plane sweep's cuts and the
    /// term's weight); adds gradients, returns the summed squared error, the distortion
    /// loss, the summed depth L1 and the free-space loss.
    fn sub_batch(
        &self,
        w: &[f32],
        rays: &RayBatch,
        s: &render::Samples,
        (r0, r1): (usize, usize),
        (depth_t, n_depth, depth_w, depth_band): (&[Option<f32>], usize, f32, f32),
        (dist_rays, free_rays, free_cuts, free_w): (&[bool], &[bool], &[f32], f32),
        grads: &mut FieldGrads,
    ) -> [f64; 4] {
        let n_total = rays.len();
        let dc = 3 * self.field.config.density_components;
        let base = s.offsets[r0] as usize;
        let m = s.offsets[r1] as usize - base;
        let inv = 2.0 / (3 * n_total) as f32;
        if m == 0 {
            // Rays that miss the box or the occupied cells still see the background.
            let bg = self.backgrounds(rays, r0, r1);
            let target = &rays.colors[r0 * 3..r1 * 3];
            let sse = bg.iter().zip(target).map(|(b, c)| ((b - c) as f64).powi(2)).sum();
            if let Some(e) = &self.field.environment {
                let d: Vec<f32> = bg.iter().zip(target).map(|(b, c)| inv * (b - c)).collect();
                e.backward(&rays.directions[r0 * 3..r1 * 3], &bg, &d, &mut grads.environment);
            }
            return [sse, 0.0, 0.0, 0.0];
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
        let cfg = &self.config;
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
                        distortion: cfg.distortion_weight / n_total as f32,
                        random_background: cfg.random_background,
                        depth: depth_w / n_depth.max(1) as f32,
                        depth_band,
                        depth_targets: depth_t.get(ra..rb).unwrap_or(&[]),
                        distortion_rays: dist_rays.get(ra..rb).unwrap_or(&[]),
                        free_space: free_w / n_total as f32,
                        free_space_rays: free_rays.get(ra..rb).unwrap_or(&[]),
                        free_space_cuts: free_cuts.get(ra..rb).unwrap_or(&[]),
                    }),
                )
            })
            .collect();
        let mut sums = [0.0f64; 4];
        let (mut unit_app, mut d_app) = (Vec::new(), Vec::new());
        for p in parts {
            let g = p.grads.expect("training chunks return gradients");
            engine::parallel::add_assign(&mut grads.basis, &g.basis);
            engine::parallel::add_assign(&mut grads.mlp, &g.mlp);
            engine::parallel::add_assign(&mut grads.environment, &g.environment);
            for (a, b) in sums.iter_mut().zip([p.sse, p.dist, p.depth_l1, p.free]) {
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

    /// Forward (and, when `d_dens` is given, backward) of rays `ra..rb`. Densities are
    /// evaluated at every sample, appearance only where the rendering weight exceeds
    /// [`WEIGHT_THRESHOLD`] (TensoRF's `rayMarch_weight_thres`): the colour MLP is most of
    /// the cost and the other samples contribute nothing visible. `loss(color, d_color)`
    /// fills the colour gradient and returns the summed squared error. With `backward` the
    /// gradients of the colour loss and of the [`ChunkTerms`] are computed too.
    #[allow(clippy::too_many_arguments)]
    fn chunk(
        &self,
        w: &[f32],
        rays: &RayBatch,
        s: &render::Samples,
        ra: usize,
        rb: usize,
        ws: &mut FieldWorkspace,
        loss: impl Fn(&[f32], &mut [f32]) -> f64,
        backward: Option<ChunkTerms<'_>>,
    ) -> ChunkGrads {
        let opts = self.render_options();
        let ds = self.field.config.distance_scale;
        let (sa, sb) = (s.offsets[ra] as usize, s.offsets[rb] as usize);
        let local: Vec<u32> = s.offsets[ra..=rb].iter().map(|o| o - sa as u32).collect();
        let (t, deltas) = (&s.t[sa..sb], &s.deltas[sa..sb]);
        self.field.forward_density(&s.positions[sa * 3..sb * 3], ws);
        let sigma: Vec<f32> = ws.sigma().iter().map(|v| v * ds).collect();
        let m = sb - sa;
        let mut colors = vec![0.0f32; m * 3];
        let weights = render_density(&local, t, deltas, &sigma, &colors, &opts).weights;
        let selected: Vec<usize> = (0..m).filter(|&j| weights[j] > WEIGHT_THRESHOLD).collect();
        let mut unit_sel = Vec::with_capacity(selected.len() * 3);
        let mut dirs_sel = Vec::with_capacity(selected.len() * 3);
        let mut ray_of = Vec::with_capacity(m);
        for r in ra..rb {
            for _ in s.offsets[r]..s.offsets[r + 1] {
                ray_of.push(r);
            }
        }
        for &j in &selected {
            unit_sel.extend_from_slice(&ws.unit_positions()[j * 3..j * 3 + 3]);
            dirs_sel.extend_from_slice(&rays.directions[ray_of[j] * 3..ray_of[j] * 3 + 3]);
        }
        // The colour pass keeps its own buffers in the workspace, beside the density part.
        self.field.forward_color_unit(w, &unit_sel, &dirs_sel, ws);
        for (k, &j) in selected.iter().enumerate() {
            colors[j * 3..j * 3 + 3].copy_from_slice(&ws.rgb()[k * 3..k * 3 + 3]);
        }
        let mut out = render_density(&local, t, deltas, &sigma, &colors, &opts);
        // A random background per ray (training only): what the rays leave unexplained
        // cannot be painted with a fixed colour, so closed rooms must become opaque. Or
        // the learned one, in training and rendering alike.
        let bg: Vec<f32> = match &backward {
            Some(ChunkTerms { random_background: true, .. }) => (ra..rb)
                .flat_map(|r| {
                    let mut h = Rng::new((self.step as u64) << 32 ^ r as u64);
                    [h.uniform(), h.uniform(), h.uniform()]
                })
                .collect(),
            _ if self.field.environment.is_some() => self.backgrounds(rays, ra, rb),
            _ => Vec::new(),
        };
        if !bg.is_empty() {
            environment::composite(&mut out.color, &out.opacity, &bg, opts.background);
        }
        let mut dcol = vec![0.0f32; (rb - ra) * 3];
        let sse = loss(&out.color, &mut dcol);
        let Some(ChunkTerms {
            d_dens: dd,
            distortion: dist_w,
            depth: depth_w,
            depth_band,
            depth_targets,
            distortion_rays,
            free_space: free_w,
            free_space_rays,
            free_space_cuts,
            ..
        }) = backward
        else {
            return ChunkGrads {
                sse,
                dist: 0.0,
                depth_l1: 0.0,
                free: 0.0,
                out: Some(out),
                grads: None,
                unit_app: vec![],
                d_app: vec![],
            };
        };
        let mut d_w = vec![0.0f32; m];
        let dist = if dist_w > 0.0 && distortion_rays.is_empty() {
            render::losses::distortion(&local, t, deltas, &out.weights, dist_w, &mut d_w)
        } else if dist_w > 0.0 {
            let mut sum = 0.0;
            for (r, _) in distortion_rays.iter().enumerate().filter(|(_, on)| **on) {
                let (a, b) = (local[r] as usize, local[r + 1] as usize);
                let w = &out.weights[a..b];
                sum += render::losses::distortion(
                    &[0, (b - a) as u32],
                    &t[a..b],
                    &deltas[a..b],
                    w,
                    dist_w,
                    &mut d_w[a..b],
                );
            }
            sum
        } else {
            0.0
        };
        let free = match free_w > 0.0 {
            true if !free_space_cuts.is_empty() => {
                crate::terms::free_space_before(&local, t, &out.weights, free_space_cuts, free_w, &mut d_w)
            }
            true => crate::terms::free_space_ahead(
                &local,
                t,
                &out.weights,
                (self.config.free_space_margin, self.config.free_space_min_peak),
                free_w,
                free_space_rays,
                &mut d_w,
            ),
            false => 0.0,
        };
        let (d_op, d_bg) = match bg.is_empty() {
            true => (Vec::new(), Vec::new()),
            false => environment::composite_backward(&dcol, &out.opacity, &bg, opts.background),
        };
        // Depth supervision: L1 between Σ w t and the measured depth (ray parameter).
        let (depth_l1, d_depth) = crate::terms::depth_l1_beyond(&out.depth, depth_targets, depth_band, 1.0);
        let d_depth: Vec<f32> = d_depth.iter().map(|g| g * depth_w).collect();
        let rg = RenderGrads {
            color: Some(&dcol),
            weights: (dist_w > 0.0 || free_w > 0.0).then_some(&d_w[..]),
            opacity: (!bg.is_empty()).then_some(&d_op[..]),
            depth: (depth_w > 0.0).then_some(&d_depth[..]),
        };
        let mut sg = render_density_backward(&local, t, deltas, &sigma, &colors, &opts, &rg);
        let d0 = self.config.near_gradient_distance;
        if d0 > 0.0 {
            // Gradient scaling by the squared distance to the camera: the volume just in
            // front of a camera is crossed by all its rays and would otherwise learn fastest.
            for j in 0..m {
                let f = (t[j] * t[j] / (d0 * d0)).min(1.0);
                sg.opacity[j] *= f;
                for k in 0..3 {
                    sg.color[j * 3 + k] *= f;
                }
            }
        }
        let d_sigma: Vec<f32> = sg.opacity.iter().map(|v| v * ds).collect();
        self.field.backward_density(&d_sigma, ws, dd);
        let mut d_rgb_sel = Vec::with_capacity(selected.len() * 3);
        for &j in &selected {
            d_rgb_sel.extend_from_slice(&sg.color[j * 3..j * 3 + 3]);
        }
        let ac = 3 * self.field.config.appearance_components;
        let mut d_app = vec![0.0f32; selected.len() * ac];
        let mut g = FieldGrads {
            density: vec![],
            appearance: vec![],
            basis: vec![0.0; self.field.basis.len()],
            mlp: vec![0.0; self.field.mlp.grad_len()],
            environment: vec![0.0; Environment::param_count(self.field.environment.as_ref())],
        };
        if let Some(e) = &self.field.environment {
            e.backward(&rays.directions[ra * 3..rb * 3], &bg, &d_bg, &mut g.environment);
        }
        self.field.backward_color(w, &d_rgb_sel, ws, &mut g, &mut d_app);
        ChunkGrads { sse, dist, depth_l1, free, out: None, grads: Some(g), unit_app: unit_sel, d_app }
    }

    /// Upsampling and mask updates due at the current step.
    fn apply_schedule(&mut self) -> Result<(), TrainError> {
        let cfg = self.config.clone();
        while self.masks_done < cfg.mask_update_at.len()
            && self.step >= cfg.step_at(cfg.mask_update_at[self.masks_done]).max(1)
        {
            self.update_mask(self.masks_done == 0)?;
            self.masks_done += 1;
        }
        while self.upsamples_done < cfg.upsample_at.len()
            && self.step >= cfg.step_at(cfg.upsample_at[self.upsamples_done]).max(1)
        {
            self.upsamples_done += 1;
            let res = resolution_for(cfg.voxels_after(self.upsamples_done), self.field.bbox.extent().to_array());
            self.set_resolution(res, None);
        }
        Ok(())
    }

    /// Resamples both tensors to `res` (over `region` of the current box, in unit
    /// coordinates, when the box shrinks), resets the optimiser state as TensoRF does, and
    /// recomputes the march step.
    fn set_resolution(&mut self, res: [usize; 3], region: Option<([f32; 3], [f32; 3])>) {
        let (lo, hi) = region.unwrap_or(([0.0; 3], [1.0; 3]));
        self.field.density = self.field.density.resample_region(lo, hi, res);
        self.field.appearance = self.field.appearance.resample_region(lo, hi, res);
        self.field.config.resolution = res;
        self.opt = adams(&self.field, &self.config, self.step);
        self.march_step = grid_step(&bbox32(&self.field.bbox), res.map(|r| r as u32), self.config.step_ratio);
    }

    /// Recomputes the occupancy mask from the field's alpha at the march step (dilated by
    /// one cell, TensoRF's 3³ max-pool); with `shrink`, first shrinks the box to the
    /// occupied cells.
    fn update_mask(&mut self, shrink: bool) -> Result<(), TrainError> {
        let res = self.field.config.resolution.map(|r| (r as u32).clamp(2, 256));
        let step = self.march_step;
        let field = &self.field;
        let grid = OccupancyGrid::build(bbox32(&field.bbox), res, self.config.alpha_mask_threshold, |p| {
            let mut a = vec![0.0; p.len() / 3];
            a.par_chunks_mut(4096).zip(p.par_chunks(4096 * 3)).for_each(|(o, q)| field.alpha_at(q, step, o));
            a
        })?
        .dilated(1);
        // A mask built before the field has any density would be empty and stop training
        // for good (no samples, no gradients): keep marching the whole box until it has.
        if grid.count_occupied() * 10_000 < grid.num_cells() {
            return Ok(());
        }
        if shrink {
            if let Some(ob) = grid.occupied_bounds() {
                let old = self.field.bbox;
                let new_box = ob.to_aabb();
                let ext = old.extent();
                let lo = ((new_box.min - old.min) / ext).as_vec3().to_array();
                let hi = ((new_box.max - old.min) / ext).as_vec3().to_array();
                let shrinks =
                    (new_box.extent().x * new_box.extent().y * new_box.extent().z) < 0.98 * (ext.x * ext.y * ext.z);
                if shrinks {
                    self.field.bbox = new_box;
                    let res =
                        resolution_for(self.config.voxels_after(self.upsamples_done), new_box.extent().to_array());
                    self.set_resolution(res, Some((lo, hi)));
                }
            }
        }
        self.occupancy = Some(grid);
        Ok(())
    }

    /// Renders one frame (any index: held-out views too): colour (H·W × 3), z-depth in
    /// world units where the accumulated opacity is above 0.5 (else 0), opacity.
    pub fn render_frame(&self, index: usize) -> Result<FrameRender, TrainError> {
        let rays = self.sampler.frame_rays(index)?;
        let mut rng = Rng::new(0);
        let s = self.march(&rays, false, &mut rng)?;
        let w = self.field.mlp.effective_weights();
        let n = rays.len();
        let scale = self.sampler.scene().normalization.scale as f32;
        let chunks: Vec<(usize, usize)> = (0..n).step_by(256).map(|a| (a, (a + 256).min(n))).collect();
        let parts: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWorkspace::default, |ws, &(ra, rb)| {
                let out = self
                    .chunk(&w, &rays, &s, ra, rb, ws, |_, _| 0.0, None)
                    .out
                    .expect("forward-only chunks return renders");
                let depth: Vec<f32> = (ra..rb)
                    .map(|r| {
                        let o = out.opacity[r - ra];
                        if o > 0.5 {
                            out.depth[r - ra] / o / scale * rays.z_scales[r]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                (out.color, depth, out.opacity)
            })
            .collect();
        let mut fr = FrameRender {
            color: Vec::with_capacity(n * 3),
            depth: Vec::with_capacity(n),
            opacity: Vec::with_capacity(n),
            target: rays.colors.clone(),
        };
        for (c, d, o) in parts {
            fr.color.extend(c);
            fr.depth.extend(d);
            fr.opacity.extend(o);
        }
        Ok(fr)
    }

    /// The frozen prior.
    pub fn prior(&self) -> Prior {
        Prior::new(self.field.clone(), self.march_step, self.sampler.scene().normalization)
    }

    /// Writes the full training state atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut t = Tensors::default();
        let f = &self.field;
        f.write_tensors(&mut t);
        t.insert_adam_moments(&self.opt);
        self.ledger.write(&mut t);
        let meta = [
            ("step", self.step.to_string()),
            ("upsamples_done", self.upsamples_done.to_string()),
            ("masks_done", self.masks_done.to_string()),
            ("rng", self.rng.state().to_string()),
            (
                "adam_steps",
                serde_json::to_string(&self.opt.iter().map(|o| o.step).collect::<Vec<_>>()).unwrap_or_default(),
            ),
            ("bbox", serde_json::to_string(&f.bbox).unwrap_or_default()),
            ("field_config", serde_json::to_string(&f.config).unwrap_or_default()),
            ("config", self.config.to_toml()),
            ("march_step", self.march_step.to_string()),
            ("scene", self.sampler.scene().fingerprint()),
        ];
        for (k, v) in meta {
            t.metadata.insert(k.into(), v);
        }
        // The mask is a function of the field at the step it was built, so it is stored
        // (not rebuilt) for the resumed run to sample exactly the same points.
        if let Some(g) = &self.occupancy {
            t.metadata.insert("occupancy".into(), serde_json::to_string(g).unwrap_or_default());
        }
        t.save(path)?;
        Ok(())
    }

    /// Restores the state saved by [`Trainer::save_checkpoint`] (same scene, same config).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        let t = Tensors::load(path)?;
        let bad = |m: String| TrainError::Checkpoint(CheckpointError::Invalid { path: path.into(), msg: m });
        let meta = |k: &str| t.metadata.get(k).cloned().ok_or_else(|| bad(format!("metadata has no '{k}'")));
        let num =
            |k: &str| -> Result<u64, TrainError> { meta(k)?.parse::<u64>().map_err(|_| bad(format!("bad '{k}'"))) };
        let cfg = PriorConfig::from_toml(&meta("config")?, "checkpoint config").map_err(|e| bad(e.to_string()))?;
        if !cfg.same_run_as(&self.config, self.sampler.scene()) {
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint was made with a different configuration; remove it or run with the same options",
                path.display()
            )));
        }
        if let Some(both) = self.sampler.scene().fingerprint_mismatch(t.metadata.get("scene").map(String::as_str)) {
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint was made on another scene or at another downscale ({both}); remove it or resume on the same data",
                path.display()
            )));
        }
        let fc: FieldConfig = serde_json::from_str(&meta("field_config")?).map_err(|e| bad(e.to_string()))?;
        if fc.environment_degree.is_some() != self.config.learns_background(self.sampler.scene()) {
            // A checkpoint written before the `background` key existed reads as its default.
            let (field, run) = if fc.environment_degree.is_some() {
                ("has a", "does not learn one")
            } else {
                ("has no", "learns one")
            };
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint's field {field} learned background and this run's configuration {run}; remove it or set `background` to match",
                path.display(),
            )));
        }
        let bbox: geom::Aabb = serde_json::from_str(&meta("bbox")?).map_err(|e| bad(e.to_string()))?;
        let mut field = RadianceField::new(fc, bbox, 0);
        field.read_tensors(&t, path)?;
        self.field = field;
        self.step = num("step")? as usize;
        self.upsamples_done = num("upsamples_done")? as usize;
        self.masks_done = num("masks_done")? as usize;
        self.rng = Rng::from_state(num("rng")?);
        self.march_step = meta("march_step")?.parse().map_err(|_| bad("bad 'march_step'".into()))?;
        let steps: Vec<usize> = serde_json::from_str(&meta("adam_steps")?).map_err(|e| bad(e.to_string()))?;
        self.opt = adams(&self.field, &self.config, 0);
        t.read_adam_moments(&mut self.opt, path)?;
        for (i, o) in self.opt.iter_mut().enumerate() {
            o.step = *steps.get(i).ok_or_else(|| bad("bad 'adam_steps'".into()))?;
        }
        self.ledger = engine::checkpoint::RunLedger::read(&t, path)?;
        self.occupancy = match t.metadata.get("occupancy") {
            Some(text) => Some(serde_json::from_str(text).map_err(|e| bad(format!("bad occupancy grid: {e}")))?),
            None => None,
        };
        Ok(())
    }
}

/// A rendered frame.
#[derive(Debug, Clone)]
pub struct FrameRender {
    pub color: Vec<f32>,
    /// z-depth in world units, 0 where the opacity is below 0.5.
    pub depth: Vec<f32>,
    pub opacity: Vec<f32>,
    /// The frame's pixels, for comparison.
    pub target: Vec<f32>,
}
