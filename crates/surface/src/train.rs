//! Training the SDF (paper Eq. 11 without the multi-view and depth terms):
//!
//!   L = L_rgb (L1) + λ1(t)·L_σ + λ2(t)·L_c + λ3·L_eik.
//!
//! One step: draw rays → K + 1 stratified points per ray inside the scene box (one jitter
//! per ray, so the K sections have equal length) → the frozen prior's density at the
//! section midpoints (for L_σ) and its colour where it is confidently occupied (for L_c)
//! → in parallel chunks of rays: SDF and features at the points, NeuS section opacities,
//! colour at each section's first point, volume rendering, the loss gradients, and the
//! backward pass down to per-point hash-feature gradients → the eikonal term on central
//! finite-difference gradients at one random point per ray and one random point of the box
//! per ray (six extra SDF evaluations each; the loss's gradient flows through them, so no
//! second derivatives are needed) → one level-parallel scatter into the hash tables →
//! Adam on the four groups.
//!
//! A step whose loss or gradients are not finite is not applied: the trainer restores the
//! last good state (kept every [`GOOD_EVERY`] steps), halves the learning rates and goes on.

use crate::config::SurfaceConfig;
use crate::field::{FieldConfig, FieldWs, SdfField};
use crate::neus;
use data::Scene;
use engine::checkpoint::{CheckpointError, Tensors};
use engine::{Adam, AdamConfig, Schedule};
use prior::Prior;
use rayon::prelude::*;
use render::environment::{self, Environment};
use render::volume::{render_alpha, render_alpha_backward};
use render::{ray_box, Aabb32, RaySampler, RenderGrads, RenderOptions, Rng};
use std::path::Path;

/// Rays per parallel task.
const RAY_CHUNK: usize = 64;
/// Fixed inverse deviation of the up-sampling pass (NeuS's first round uses 64).
pub const UPSAMPLE_S: f32 = 64.0;
/// Points (× 6 central-difference probes) per parallel task.
const PROBE_CHUNK: usize = 128;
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
    pub lambda_sigma: f32,
    pub lambda_color: f32,
    pub s: f32,
    /// Whether the step was rejected (non-finite) and the state rolled back.
    pub rolled_back: bool,
    /// Source-view rays added by the multi-view constraint (of `multiview_candidates`
    /// projections that passed the visibility check).
    pub multiview_rays: usize,
    pub multiview_candidates: usize,
    /// Mean photometric penalty at the visible crossings (`multiview.photometric`) and how
    /// many crossings it was taken at.
    pub multiview_photometric: f32,
    pub multiview_photometric_pairs: usize,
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

pub struct Trainer<'a> {
    pub config: SurfaceConfig,
    pub field: SdfField,
    /// Hash grid, SDF MLP, colour MLP, ln s, learned background (empty when fixed).
    opt: [Adam; 5],
    sampler: RaySampler<'a>,
    prior: Option<&'a Prior>,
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
    good: Option<(SdfField, [Adam; 5])>,
    sources: crate::multiview::SourceViews,
    /// Training camera centres, normalised frame (n × 3).
    camera_points: Vec<f32>,
    /// Training frames with a depth map or normals (`+mono` draws its groups from them).
    mono_frames: Vec<usize>,
    /// The plane sweep's surface points (normalised frame, n × 3; empty while
    /// `sweep_points.weight` is 0).
    sweep_points: Vec<f32>,
    /// Their cells (`sweep_points.override_cell`), where L_σ does not hold the prior's
    /// empty space.
    sweep_cells: crate::sweep::Cells,
    /// Blurred grey levels of the training frames (`multiview.photometric` > 0).
    grey: Vec<Option<crate::multiview::photometric::GreyImage>>,
}

/// Step of the central differences along a ray at a crossing (normalised units).
const CROSSING_EPS: f32 = 1e-3;

/// The depth-consistency patches of the `crossing` variant, `size` rays each, one after
/// the other: the rays (normalised frame, n × 3 each), their first crossings at the step's
/// start, and |cos⟨n, d_i⟩| of each.
#[derive(Default)]
struct CrossingPatches {
    size: usize,
    origins: Vec<f32>,
    dirs: Vec<f32>,
    t: Vec<f32>,
    cos: Vec<f32>,
}

/// The `+mono` cues of a step's groups.
#[derive(Default)]
struct MonoTargets {
    depth: Vec<Option<f32>>,
    normal: Vec<Option<[f32; 3]>>,
    /// Groups with at least three depths (the fit's minimum), rays with a normal.
    depth_groups: usize,
    normal_rays: usize,
}

/// Per-chunk results.
#[derive(Default)]
struct Chunk {
    rgb_l1: f64,
    sse: f64,
    sigma: f64,
    color: f64,
    depth: f64,
    sensor_depth: f64,
    mono_depth: f64,
    mono_normal: f64,
    /// ∂L/∂g of the central-difference SDF gradient at each `+mono` section in the chunk
    /// (its global index among them, then the three values).
    mono_d_g: Vec<(usize, [f32; 3])>,
    /// One point per opaque ray drawn from its rendering weights (the curvature term's
    /// points, when it is on).
    surface_points: Vec<f32>,
    d_feat: Vec<f32>,
    g_sdf: Vec<f32>,
    g_col: Vec<f32>,
    d_log_s: f64,
    /// Gradient of the learned background's coefficients.
    g_env: Vec<f32>,
}

impl Chunk {
    /// The L1 colour term of `rendered` against `target` (both n × 3): adds its sum and the
    /// squared error to the chunk's totals and returns ∂L/∂rendered, with `inv` the mean's
    /// factor over the batch.
    fn color_l1(&mut self, rendered: &[f32], target: &[f32], inv: f32) -> Vec<f32> {
        rendered
            .iter()
            .zip(target)
            .map(|(r, c)| {
                let e = r - c;
                self.rgb_l1 += e.abs() as f64;
                self.sse += (e * e) as f64;
                inv * e.signum()
            })
            .collect()
    }
}

fn adams(field: &SdfField, cfg: &SurfaceConfig, step: usize, lr_scale: f32) -> [Adam; 5] {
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
    [
        mk(field.encoder.params().len(), cfg.lr_grid, grid),
        mk(field.sdf_mlp.params.len(), cfg.lr_mlp, mlp),
        mk(field.color_mlp.params.len(), cfg.lr_mlp, mlp),
        mk(1, cfg.lr_s, mlp),
        mk(Environment::param_count(field.environment.as_ref()), environment::LEARNING_RATE, mlp),
    ]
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
        let sampler = RaySampler::new(scene)?;
        let b = scene.normalization.box_to_normalized(&scene.bounds);
        let bbox = Aabb32::from_aabb(&b);
        let fc = FieldConfig {
            init_radius: initial_radius(scene, &config),
            inverted: config.inverted,
            environment_degree: config.background.learned_for(scene).then_some(config.background_degree),
            ..FieldConfig::for_kind(config.field)
        };
        let mut field = SdfField::new(fc, bbox.min, bbox.max, seed);
        // A learned background starts from the prior's, where it learned one of the same degree.
        if let (Some(e), Some(pe)) = (&mut field.environment, prior.and_then(|p| p.field.environment.as_ref())) {
            if pe.degree == e.degree {
                e.coeffs.clone_from(&pe.coeffs);
            }
        }
        let opt = adams(&field, &config, 0, 1.0);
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
        let (sweep_points, released) = if config.sweep_points.weight > 0.0 {
            crate::sweep::sweep_points(scene, &sampler, &config.sweep_points, &bbox)?
        } else {
            Default::default()
        };
        let sweep_cells = crate::sweep::Cells::new(&released, config.sweep_points.override_cell);
        let mut grey = vec![None; scene.frames.len()];
        if config.multiview.enabled && config.multiview.photometric > 0.0 {
            use crate::multiview::photometric::GreyImage;
            let blurred: Vec<(usize, GreyImage)> = sampler
                .train_frames()
                .par_iter()
                .map(|&f| (f, GreyImage::blurred(&scene.images[f], config.multiview.photometric_blur)))
                .collect();
            for (f, g) in blurred {
                grey[f] = Some(g);
            }
        }
        Ok(Trainer {
            grey,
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

    /// How many points the plane sweep found (`sweep_points`; 0 when the term is off).
    pub fn sweep_point_count(&self) -> usize {
        self.sweep_points.len() / 3
    }

    fn progress(&self) -> f64 {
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
    fn fd_step(&self) -> f32 {
        let ext = (0..3).map(|a| self.bbox.max[a] - self.bbox.min[a]).fold(0.0f32, f32::max);
        match self.field.encoder.as_grid() {
            Some(g) => ext / g.resolutions[g.active_levels.max(1) - 1] as f32,
            None => ext / 1024.0,
        }
    }

    /// Section ends of each ray: K + 1 stratified points inside the box, then (when
    /// `fine_samples` > 0) NeuS's hierarchical up-sampling: the current SDF at those points
    /// (forward only) gives section weights with a fixed inverse deviation
    /// [`UPSAMPLE_S`], and `fine_samples` more points are drawn from them by inverse CDF
    /// (stratified with the ray's jitter) and merged in order.
    fn ray_points(&self, origins: &[f32], dirs: &[f32], jitter: &[f32]) -> (Vec<u32>, Vec<f32>) {
        let (ends, ts) = self.coarse_points(origins, dirs, jitter);
        let nf = self.config.fine_samples;
        if nf == 0 {
            return (ends, ts);
        }
        let n = origins.len() / 3;
        let w = self.field.sdf_mlp.effective_weights();
        let od = 1 + self.field.config.geo_features;
        let field = &self.field;
        // With `fine_sampler = "prior"` the fine points follow the prior's rendering weights
        // along the coarse sections instead of the SDF's (fixed-s) ones.
        let prior_alpha: Option<Vec<f32>> = match (self.config.fine_sampler, self.prior) {
            (crate::config::FineSampler::Prior, Some(prior)) => {
                let mut mids = Vec::with_capacity(ts.len() * 3);
                for r in 0..n {
                    for e in ends[r] as usize..(ends[r + 1] as usize).saturating_sub(1) {
                        let t = 0.5 * (ts[e] + ts[e + 1]);
                        for a in 0..3 {
                            mids.push(origins[3 * r + a] + t * dirs[3 * r + a]);
                        }
                    }
                }
                let sigma = prior.density(&mids);
                let ds = prior.field.config.distance_scale;
                let mut alpha = Vec::with_capacity(ts.len());
                let mut k = 0;
                for r in 0..n {
                    // One entry per point (the last of each ray unused) to index like `ts`.
                    for e in ends[r] as usize..ends[r + 1] as usize {
                        if e + 1 < ends[r + 1] as usize {
                            alpha.push(1.0 - (-sigma[k] * ds * (ts[e + 1] - ts[e])).exp());
                            k += 1;
                        } else {
                            alpha.push(0.0);
                        }
                    }
                }
                Some(alpha)
            }
            _ => None,
        };
        let chunks: Vec<(usize, usize)> = (0..n).step_by(RAY_CHUNK).map(|a| (a, (a + RAY_CHUNK).min(n))).collect();
        let parts: Vec<(Vec<u32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWs::default, |ws, &(ra, rb)| {
                let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
                let mut pos = Vec::with_capacity((eb - ea) * 3);
                for r in ra..rb {
                    for e in ends[r] as usize..ends[r + 1] as usize {
                        for a in 0..3 {
                            pos.push(origins[3 * r + a] + ts[e] * dirs[3 * r + a]);
                        }
                    }
                }
                let mut counts = Vec::with_capacity(rb - ra);
                let mut out_t = Vec::with_capacity((eb - ea) + (rb - ra) * nf);
                let sdf: Vec<f32> = if pos.is_empty() || prior_alpha.is_some() {
                    vec![]
                } else {
                    let o = field.sdf_forward(&w, &pos, ws);
                    (0..eb - ea).map(|i| o[i * od]).collect()
                };
                for r in ra..rb {
                    let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                    if b - a < 2 {
                        counts.push((b - a) as u32);
                        out_t.extend_from_slice(&ts[a..b]);
                        continue;
                    }
                    let mut cdf = Vec::with_capacity(b - a);
                    let mut trans = 1.0f32;
                    let mut acc = 0.0f32;
                    cdf.push(0.0);
                    for k in 0..b - a - 1 {
                        let al = match &prior_alpha {
                            Some(pa) => pa[a + k],
                            None => neus::alpha(sdf[a - ea + k], sdf[a - ea + k + 1], UPSAMPLE_S),
                        };
                        acc += trans * al + 1e-5;
                        trans *= 1.0 - al;
                        cdf.push(acc);
                    }
                    let total = acc.max(1e-12);
                    let mut fine = Vec::with_capacity(nf);
                    let mut j = 0;
                    for k in 0..nf {
                        let u = (k as f32 + jitter[r]) / nf as f32 * total;
                        while j + 1 < cdf.len() - 1 && cdf[j + 1] < u {
                            j += 1;
                        }
                        let span = (cdf[j + 1] - cdf[j]).max(1e-12);
                        let frac = ((u - cdf[j]) / span).clamp(0.0, 1.0);
                        fine.push(ts[a + j] + frac * (ts[a + j + 1] - ts[a + j]));
                    }
                    // Merge two sorted lists.
                    let coarse = &ts[a..b];
                    let (mut i, mut k) = (0, 0);
                    while i < coarse.len() || k < fine.len() {
                        if k == fine.len() || (i < coarse.len() && coarse[i] <= fine[k]) {
                            out_t.push(coarse[i]);
                            i += 1;
                        } else {
                            out_t.push(fine[k]);
                            k += 1;
                        }
                    }
                    counts.push((coarse.len() + fine.len()) as u32);
                }
                (counts, out_t)
            })
            .collect();
        let mut new_ends = vec![0u32];
        let mut new_ts = Vec::with_capacity(ts.len() + n * nf);
        for (counts, t) in parts {
            for c in counts {
                new_ends.push(new_ends.last().copied().unwrap_or(0) + c);
            }
            new_ts.extend(t);
        }
        (new_ends, new_ts)
    }

    /// K + 1 stratified section ends per ray hitting the box (one jitter per ray).
    /// Distance to the first surface crossing of each ray (no gradient): the SDF at the
    /// coarse section ends, then four regula-falsi steps, each one batched evaluation.
    fn crossings(&self, o: &[f32], d: &[f32]) -> Vec<Option<f32>> {
        let n = o.len() / 3;
        let (ends, ts) = self.coarse_points(o, d, &vec![0.5; n]);
        let mut pos = Vec::with_capacity(ts.len() * 3);
        for r in 0..n {
            for &t in &ts[ends[r] as usize..ends[r + 1] as usize] {
                pos.extend((0..3).map(|a| o[3 * r + a] + t * d[3 * r + a]));
            }
        }
        let mut vals = vec![0.0f32; ts.len()];
        self.field.sdf(&pos, &mut vals);
        let per_ray: Vec<(&[f32], &[f32])> = (0..n)
            .map(|r| {
                let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                (&ts[a..b], &vals[a..b])
            })
            .collect();
        crate::multiview::first_crossings(
            &per_ray,
            |q| {
                let p: Vec<f32> =
                    q.iter().flat_map(|&(r, t)| (0..3).map(move |a| o[3 * r + a] + t * d[3 * r + a])).collect();
                let mut v = vec![0.0f32; q.len()];
                self.field.sdf(&p, &mut v);
                v
            },
            4,
            1e-4,
        )
    }

    /// Per depth-consistency patch (rays `k·n..(k+1)·n` of `pb`), |cos⟨n, d_i⟩| of each
    /// ray when the patch counts: its centre ray crosses the surface, the patch's colours
    /// are flat (sgn_c) and the prior's density around the crossing on the tangent plane
    /// varies little (sgn_σ; always 1 without a prior). The normal n is the SDF's
    /// central-difference gradient at the centre's crossing.
    fn depth_patches(&self, pb: &render::RayBatch) -> Vec<Option<Vec<f32>>> {
        let dc = &self.config.depth;
        let p2 = (dc.size * dc.size) as usize;
        let np = pb.len() / p2;
        let centre = p2 / 2;
        let (co, cd): (Vec<f32>, Vec<f32>) = (
            (0..np).flat_map(|k| pb.origin(k * p2 + centre)).collect(),
            (0..np).flat_map(|k| pb.direction(k * p2 + centre)).collect(),
        );
        let hits = self.crossings(&co, &cd);
        let mut pts = Vec::with_capacity(np * 3);
        for k in 0..np {
            let t = hits[k].unwrap_or(0.0);
            pts.extend((0..3).map(|a| co[3 * k + a] + t * cd[3 * k + a]));
        }
        let h = self.fd_step();
        let probes = crate::field::central_difference_probes(&pts, h);
        let mut f = vec![0.0f32; probes.len() / 3];
        self.field.sdf(&probes, &mut f);
        let normals: Vec<f32> = (0..np)
            .flat_map(|k| {
                let g =
                    glam::Vec3::new(f[6 * k] - f[6 * k + 1], f[6 * k + 2] - f[6 * k + 3], f[6 * k + 4] - f[6 * k + 5]);
                g.normalize_or_zero().to_array()
            })
            .collect();
        let flat_density: Vec<bool> = match self.prior {
            Some(prior) => {
                prior.density_variance(&pts, &normals, dc.probe_radius, dc.probes).iter().map(|v| *v < dc.t2).collect()
            }
            None => vec![true; np],
        };
        (0..np)
            .map(|k| {
                let n = glam::Vec3::from_slice(&normals[3 * k..3 * k + 3]);
                let rays = k * p2..(k + 1) * p2;
                let ok = hits[k].is_some()
                    && n != glam::Vec3::ZERO
                    && flat_density[k]
                    && crate::depth::flat_color(&pb.colors[rays.start * 3..rays.end * 3], dc.t1);
                ok.then(|| rays.map(|i| glam::Vec3::from_array(pb.direction(i)).dot(n).abs()).collect())
            })
            .collect()
    }

    /// The multi-view constraint's extra rays for this batch (paper §3.2): for the first
    /// `multiview.rays` reference rays, the first SDF crossing p* (coarse samples, then four
    /// regula-falsi steps), its projection into each of the reference frame's K source
    /// views, the visibility check, and for each visible pair a ray from the source camera
    /// through p* with the source pixel's (bilinear) colour as target. Also returns how
    /// many projections were checked.
    fn multiview_rays(
        &self,
        rays: &render::RayBatch,
    ) -> (render::RayBatch, usize, Vec<crate::multiview::photometric::Pair>) {
        use crate::config::VisibilityMethod;
        use crate::multiview::{bilinear, by_opacity, color_difference, project, Check};
        let mv = &self.config.multiview;
        let n = mv.rays.min(rays.len());
        let mut out = render::RayBatch::with_capacity(n * mv.k);
        let mut photo = Vec::new();
        if n == 0 {
            return (out, 0, photo);
        }
        let (o, d) = (&rays.origins[..3 * n], &rays.directions[..3 * n]);
        let hits = self.crossings(o, d);
        let scene = self.scene();
        let norm = &scene.normalization;
        // (reference ray, source frame, pixel position, source centre and p* in the normalised frame)
        let mut cand = Vec::new();
        for (r, hit) in hits.iter().enumerate() {
            let Some(t) = *hit else { continue };
            let p = [0, 1, 2].map(|a| o[3 * r + a] + t * d[3 * r + a]);
            let pw = norm.to_world(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            for &s in &self.sources.of_frame[rays.frames[r] as usize] {
                let fs = &scene.frames[s];
                let Some((px, _)) = project(&fs.intrinsics, &fs.pose, pw) else { continue };
                let on = norm.to_normalized(fs.pose.center()).as_vec3().to_array();
                cand.push((r, s, px, on, p, t));
            }
        }
        let src: Vec<[f32; 3]> = cand.iter().map(|c| bilinear(&scene.images[c.1], c.2)).collect();
        let method = if self.prior.is_none() { VisibilityMethod::Projection } else { mv.visibility };
        let check = Check { delta: mv.delta, samples: mv.samples, t0: mv.t0 };
        let pairs = || -> Vec<([f32; 3], [f32; 3])> { cand.iter().map(|c| (c.3, c.4)).collect() };
        let visible: Vec<bool> = match (method, self.prior) {
            (VisibilityMethod::Prior | VisibilityMethod::PriorNormalized, Some(prior)) => check
                .prior_colors(prior, &pairs())
                .into_iter()
                .zip(&src)
                .map(|((c, acc), sc)| {
                    let c = if method == VisibilityMethod::PriorNormalized { by_opacity(c, acc) } else { c };
                    color_difference(c, *sc) < mv.t0
                })
                .collect(),
            (VisibilityMethod::PriorTransmittance, Some(prior)) => {
                check.prior_transmittance(prior, &pairs()).into_iter().map(|t| t >= 0.5).collect()
            }
            _ => cand.iter().zip(&src).map(|(c, sc)| color_difference(rays.color(c.0), *sc) < mv.t0).collect(),
        };
        for ((c, sc), vis) in cand.iter().zip(&src).zip(&visible) {
            if !vis {
                continue;
            }
            let dv = glam::Vec3::from_array(c.4) - glam::Vec3::from_array(c.3);
            let dir = dv.normalize_or_zero();
            if dir == glam::Vec3::ZERO {
                continue;
            }
            let fwd = scene.frames[c.1].pose.forward().as_vec3();
            let pixel = [c.2.x as u32, c.2.y as u32];
            out.push(c.3, dir.to_array(), *sc, dir.dot(fwd), c.1 as u32, pixel);
            let reference = self.grey[rays.frames[c.0] as usize].as_ref().and_then(|g| {
                let [col, row] = rays.pixels[c.0];
                g.sample(glam::DVec2::new(col as f64 + 0.5, row as f64 + 0.5))
            });
            if let Some(reference) = reference {
                photo.push(crate::multiview::photometric::Pair {
                    origin: rays.origin(c.0),
                    dir: rays.direction(c.0),
                    t: c.5,
                    source: c.1,
                    reference,
                });
            }
        }
        (out, cand.len(), photo)
    }

    /// Crossings `t` of the rays `origins + t·dirs` (n × 3 each), refined in place by two
    /// Newton steps on the SDF with MLP weights `w`, and f′ = ∇f·d at each (central
    /// differences of step [`CROSSING_EPS`]). A ray meeting the surface more obliquely than
    /// f′ < −[`MIN_SLOPE`](crate::multiview::photometric::MIN_SLOPE) is left where it was.
    fn refine_crossings(&self, w: &[f32], origins: &[f32], dirs: &[f32], t: &mut [f32]) -> Vec<f32> {
        use crate::multiview::photometric::MIN_SLOPE;
        const EPS: f32 = CROSSING_EPS;
        let n = t.len();
        let mut slope = vec![0.0f32; n];
        for _ in 0..2 {
            let probes: Vec<f32> = (0..n)
                .flat_map(|i| {
                    let ti = t[i];
                    [ti - EPS, ti, ti + EPS]
                        .into_iter()
                        .flat_map(move |tt| (0..3).map(move |a| origins[3 * i + a] + tt * dirs[3 * i + a]))
                })
                .collect();
            let mut f = vec![0.0f32; 3 * n];
            self.field.sdf_with_weights(w, &probes, &mut f);
            for i in 0..n {
                slope[i] = (f[3 * i + 2] - f[3 * i]) / (2.0 * EPS);
                if slope[i] < -MIN_SLOPE {
                    t[i] -= f[3 * i + 1] / slope[i];
                }
            }
        }
        slope
    }

    /// The patches of the `crossing` depth variant: for each patch of `pb` that counts
    /// (`cos` from [`Self::depth_patches`]), its rays and their first crossings; a patch
    /// with a ray that crosses nothing is left out.
    fn crossing_patches(&self, pb: &render::RayBatch, cos: &[Option<Vec<f32>>]) -> CrossingPatches {
        let p2 = (self.config.depth.size * self.config.depth.size) as usize;
        let active: Vec<(usize, &Vec<f32>)> =
            cos.iter().enumerate().filter_map(|(k, c)| Some((k, c.as_ref()?))).collect();
        let rays: Vec<usize> = active.iter().flat_map(|&(k, _)| k * p2..(k + 1) * p2).collect();
        let origins: Vec<f32> = rays.iter().flat_map(|&i| pb.origin(i)).collect();
        let dirs: Vec<f32> = rays.iter().flat_map(|&i| pb.direction(i)).collect();
        let hits = self.crossings(&origins, &dirs);
        let mut out = CrossingPatches { size: p2, ..Default::default() };
        for (j, &(_, c)) in active.iter().enumerate() {
            let Some(t) = hits[j * p2..(j + 1) * p2].iter().copied().collect::<Option<Vec<f32>>>() else { continue };
            out.origins.extend_from_slice(&origins[3 * j * p2..3 * (j + 1) * p2]);
            out.dirs.extend_from_slice(&dirs[3 * j * p2..3 * (j + 1) * p2]);
            out.t.extend(t);
            out.cos.extend_from_slice(c);
        }
        out
    }

    /// The `crossing` depth variant's loss ([`crate::depth::Variant::Crossing`]): the sum
    /// over `patches` of each patch's loss at its refined crossings, over the `drawn`
    /// patches of the step (a patch failing a sign counts zero, as in Eq. 7). Returns it
    /// with the crossing points, their feature gradients and the MLP's gradient (weighted
    /// by `depth.weight`).
    fn crossing_depth_loss(
        &self,
        w: &[f32],
        patches: &CrossingPatches,
        drawn: usize,
    ) -> (f32, Vec<f32>, Vec<f32>, Vec<f32>) {
        use crate::multiview::photometric::MIN_SLOPE;
        if patches.t.is_empty() || drawn == 0 {
            return (0.0, Vec::new(), Vec::new(), vec![0.0f32; self.field.sdf_mlp.grad_len()]);
        }
        let (origins, dirs) = (&patches.origins, &patches.dirs);
        let mut t = patches.t.clone();
        let slope = self.refine_crossings(w, origins, dirs, &mut t);
        let lam = self.config.depth.weight / drawn as f32;
        let (mut loss, mut pts, mut d_f) = (0.0f64, Vec::new(), Vec::new());
        for start in (0..t.len()).step_by(patches.size) {
            let rays = start..start + patches.size;
            if slope[rays.clone()].iter().any(|&s| s >= -MIN_SLOPE) {
                continue;
            }
            let (l, g) =
                crate::depth::patch_loss(crate::depth::Variant::Crossing, &t[rays.clone()], &patches.cos[rays.clone()]);
            loss += l as f64;
            for (i, gi) in rays.zip(g) {
                if gi != 0.0 {
                    pts.extend((0..3).map(|a| origins[3 * i + a] + t[i] * dirs[3 * i + a]));
                    d_f.push(-lam * gi / slope[i]);
                }
            }
        }
        let (feat, g) = self.sdf_value_backward(w, &pts, |j| d_f[j]);
        ((loss / drawn as f64) as f32, pts, feat, g)
    }

    /// The photometric consistency at the visible crossings `pairs`
    /// ([`crate::multiview::photometric`]), with the SDF MLP's effective weights `w`: the
    /// mean penalty, and the points p*, their feature gradients and the MLP's gradient
    /// (already weighted by `multiview.photometric`). Each crossing is first refined by
    /// two Newton steps at `w`, so the term is a function of the weights alone.
    fn photometric_loss(
        &self,
        w: &[f32],
        pairs: &[crate::multiview::photometric::Pair],
    ) -> (f32, Vec<f32>, Vec<f32>, Vec<f32>, usize) {
        use crate::multiview::photometric::{charbonnier, MIN_SLOPE};
        const EPS: f32 = CROSSING_EPS;
        let none = || (0.0, Vec::new(), Vec::new(), vec![0.0f32; self.field.sdf_mlp.grad_len()], 0);
        if pairs.is_empty() {
            return none();
        }
        let n = pairs.len();
        let point = |p: &crate::multiview::photometric::Pair, t: f32| [0, 1, 2].map(|a| p.origin[a] + t * p.dir[a]);
        let mut t: Vec<f32> = pairs.iter().map(|p| p.t).collect();
        let origins: Vec<f32> = pairs.iter().flat_map(|p| p.origin).collect();
        let dirs: Vec<f32> = pairs.iter().flat_map(|p| p.dir).collect();
        let slope = self.refine_crossings(w, &origins, &dirs, &mut t);
        let scene = self.scene();
        let grey_at = |i: usize, ti: f32| -> Option<f32> {
            let p = point(&pairs[i], ti);
            let pw = scene.normalization.to_world(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let fs = &scene.frames[pairs[i].source];
            let (px, _) = crate::multiview::project(&fs.intrinsics, &fs.pose, pw)?;
            self.grey[pairs[i].source].as_ref()?.sample(px)
        };
        // (pair, penalty, ∂penalty/∂t)
        let kept: Vec<(usize, f32, f32)> = (0..n)
            .filter(|&i| slope[i] < -MIN_SLOPE)
            .filter_map(|i| {
                let (g, gm, gp) = (grey_at(i, t[i])?, grey_at(i, t[i] - EPS)?, grey_at(i, t[i] + EPS)?);
                let (l, dl) = charbonnier(g - pairs[i].reference);
                Some((i, l, dl * (gp - gm) / (2.0 * EPS)))
            })
            .collect();
        if kept.is_empty() {
            return none();
        }
        let m = kept.len() as f32;
        let loss = kept.iter().map(|k| k.1 as f64).sum::<f64>() / m as f64;
        let pts: Vec<f32> = kept.iter().flat_map(|k| point(&pairs[k.0], t[k.0])).collect();
        let weight = self.config.multiview.photometric;
        let (feat, g) = self.sdf_value_backward(w, &pts, |j| {
            let (i, _, dl_dt) = kept[j];
            -weight * dl_dt / slope[i] / m
        });
        (loss as f32, pts, feat, g, kept.len())
    }

    fn coarse_points(&self, origins: &[f32], dirs: &[f32], jitter: &[f32]) -> (Vec<u32>, Vec<f32>) {
        let k = self.config.sections;
        let mut ends = vec![0u32];
        let mut ts = Vec::new();
        for r in 0..origins.len() / 3 {
            let o = [origins[3 * r], origins[3 * r + 1], origins[3 * r + 2]];
            let d = [dirs[3 * r], dirs[3 * r + 1], dirs[3 * r + 2]];
            if let Some((t0, t1)) = ray_box(o, d, &self.bbox) {
                let t0 = t0.max(0.0);
                if t1 > t0 {
                    let len = (t1 - t0) / (k as f32 + 1.0);
                    for i in 0..=k {
                        ts.push(t0 + (i as f32 + jitter[r]) * len);
                    }
                }
            }
            ends.push(ts.len() as u32);
        }
        (ends, ts)
    }

    /// `+mono`: `groups` images drawn from the frames with cues, `rays_per_group` random
    /// pixels of each, one group after the other.
    fn mono_rays(&self, rng: &mut Rng) -> Result<render::RayBatch, TrainError> {
        let mc = &self.config.mono;
        let mut batch = render::RayBatch::with_capacity(mc.groups * mc.rays_per_group);
        for _ in 0..mc.groups {
            let f = self.mono_frames[(rng.next_u64() % self.mono_frames.len() as u64) as usize];
            let k = &self.scene().frames[f].intrinsics;
            let pixels: Vec<[u32; 2]> = (0..mc.rays_per_group)
                .map(|_| {
                    let c = ((rng.uniform() * k.width as f32) as u32).min(k.width - 1);
                    let r = ((rng.uniform() * k.height as f32) as u32).min(k.height - 1);
                    [c, r]
                })
                .collect();
            batch.append(&self.sampler.rays_at(f, &pixels)?);
        }
        Ok(batch)
    }

    /// The cues of rays `n0..` (the `+mono` groups): depth (any kind; only its affine
    /// relation to the rendered depth is used) and camera-space unit normals.
    fn mono_targets(&self, rays: &render::RayBatch, n0: usize) -> MonoTargets {
        let scene = self.scene();
        let gs = self.config.mono.rays_per_group.max(1);
        let mut t = MonoTargets::default();
        for k in n0..rays.len() {
            let f = rays.frames[k] as usize;
            let [col, row] = rays.pixels[k];
            t.depth.push(scene.depths.get(f).and_then(|d| d.as_ref()).and_then(|d| d.get(col, row)).map(|v| v as f32));
            let n = scene.normals.get(f).and_then(|n| n.as_ref()).map(|n| glam::Vec3::from(n.get(col, row)));
            t.normal.push(n.and_then(|n| n.try_normalize()).map(|n| n.into()));
        }
        t.normal_rays = t.normal.iter().filter(|n| n.is_some()).count();
        t.depth_groups = t.depth.chunks(gs).filter(|g| g.iter().filter(|d| d.is_some()).count() >= 3).count();
        t
    }

    /// One training step.
    pub fn train_step(&mut self) -> Result<StepLog, TrainError> {
        self.set_active_levels();
        let cfg = self.config.clone();
        let mut rng = Rng::from_state(self.rng.state());
        let mut rays = self.sampler.sample(cfg.batch_rays, &mut rng);
        let (mut mv_added, mut mv_cand, mut photo_pairs) = (0, 0, Vec::new());
        if cfg.multiview.enabled && self.progress() >= cfg.multiview.from {
            let (extra, cand, pairs) = self.multiview_rays(&rays);
            mv_added = extra.len();
            mv_cand = cand;
            photo_pairs = pairs;
            rays.append(&extra);
        }
        // Depth-consistency patches go last, each whole inside one chunk.
        let n_plain = rays.len();
        let p2 = (cfg.depth.size * cfg.depth.size) as usize;
        let mut patch_cos: Vec<Option<Vec<f32>>> = Vec::new();
        let on_crossings = cfg.depth.variant == crate::depth::Variant::Crossing;
        let mut crossing_patches = CrossingPatches::default();
        if cfg.depth.enabled && self.progress() >= cfg.depth.from {
            let pb = self.sampler.sample_patches(cfg.depth.patches, cfg.depth.size, cfg.depth.stride, &mut rng)?;
            patch_cos = self.depth_patches(&pb);
            if on_crossings {
                crossing_patches = self.crossing_patches(&pb, &patch_cos);
            }
            rays.append(&pb);
        }
        let n_active = patch_cos.iter().filter(|c| c.is_some()).count();
        // Eq. 7 sums over the rays with sgn_c·sgn_σ inside the sum: a patch that fails a
        // sign contributes zero but still counts in the mean, as a ray the colour loss
        // averages over does. (A mean over the passing patches alone made each of them pull
        // |R|/|passing| times harder, ~2.7× on the small room, and raised the walls' RMS.)
        let n_patches = patch_cos.len();
        // `+mono` groups go after the patches, one group per chunk.
        let n_mono0 = rays.len();
        let mc = &cfg.mono;
        if mc.enabled && self.progress() >= mc.from {
            rays.append(&self.mono_rays(&mut rng)?);
        }
        let mono = self.mono_targets(&rays, n_mono0);
        // `+depth`: the measured depth of each plain ray's pixel as a ray parameter.
        let sensor_t: Vec<Option<f32>> = if cfg.sensor_depth.enabled && self.progress() >= cfg.sensor_depth.from {
            self.sampler.metric_depth_targets(&rays, cfg.batch_rays.min(n_plain))
        } else {
            Vec::new()
        };
        let n_sensor = sensor_t.iter().filter(|t| t.is_some()).count();
        let lam_z = cfg.sensor_depth.weight / n_sensor.max(1) as f32;
        let lam_d = cfg.depth.weight / n_patches.max(1) as f32;
        let n_rays = rays.len();
        let jitter: Vec<f32> = (0..n_rays).map(|_| rng.uniform()).collect();
        let eik_pick: Vec<f32> = (0..n_rays).map(|_| rng.uniform()).collect();
        let eik_box: Vec<f32> = (0..n_rays * 3).map(|_| rng.uniform()).collect();
        let sp = &cfg.sweep_points;
        let n_sweep = self.sweep_points.len() / 3;
        let sweep_pick: Vec<usize> = if sp.weight > 0.0 && n_sweep > 0 && self.progress() >= sp.from {
            (0..sp.batch).map(|_| (rng.next_u64() % n_sweep as u64) as usize).collect()
        } else {
            Vec::new()
        };
        self.rng = rng;
        let (ends, ts) = self.ray_points(&rays.origins, &rays.directions, &jitter);
        let ray_of_end: Vec<usize> =
            (0..n_rays).flat_map(|r| std::iter::repeat_n(r, (ends[r + 1] - ends[r]) as usize)).collect();
        let (ro, rd) = (&rays.origins, &rays.directions);
        let pos: Vec<f32> = ts
            .iter()
            .zip(&ray_of_end)
            .flat_map(|(&t, &r)| (0..3).map(move |a| ro[3 * r + a] + t * rd[3 * r + a]))
            .collect();
        // Prior queries for all sections up front (each call is parallel inside).
        let progress = self.progress();
        let lam_curv = match cfg.curvature_until {
            u if u > 0.0 => cfg.lambda_curvature * (1.0 - progress / u).max(0.0) as f32,
            _ => cfg.lambda_curvature,
        };
        let lam_s = cfg.prior_weight(cfg.lambda_sigma, progress);
        let lam_c = cfg.prior_weight(cfg.lambda_color, progress);
        let sec_count: usize = (0..n_rays).map(|r| ((ends[r + 1] - ends[r]) as usize).saturating_sub(1)).sum();
        let mut sec_first = Vec::with_capacity(sec_count); // index of the section's first point
        for r in 0..n_rays {
            for e in ends[r] as usize..(ends[r + 1] as usize).saturating_sub(1) {
                sec_first.push(e);
            }
        }
        let (prior_alpha, prior_w, prior_rgb) =
            self.prior_targets(&pos, &ts, &sec_first, &ray_of_end, &rays.directions, lam_s, lam_c);
        let n_sup: f32 = prior_w.iter().filter(|w| **w > 0.0).count().max(1) as f32;
        let n_occ = prior_rgb.iter().filter(|c| c.is_some()).count().max(1) as f32;
        let w_sdf = self.field.sdf_mlp.effective_weights();
        let w_col = self.field.color_mlp.effective_weights();
        let s = self.field.s();
        let opts = RenderOptions::default().with_background(self.background);
        let field = &self.field;
        let g_dim = field.config.geo_features;
        let fd_dim = field.encoder.output_dim();
        let env_len = Environment::param_count(field.environment.as_ref());
        // Section offsets per ray (K per ray with K + 1 points).
        let mut sec_off = vec![0usize];
        for r in 0..n_rays {
            sec_off.push(sec_off[r] + ((ends[r + 1] - ends[r]) as usize).saturating_sub(1));
        }
        // `+mono` normals: the central-difference SDF gradient at every section of the
        // groups' rays (forward only; the backward follows the rendering).
        let mono_sec0 = sec_off[n_mono0];
        let mono_g: Vec<f32> = if mono.normal_rays > 0 && mc.normal_weight > 0.0 {
            let pts: Vec<f32> =
                sec_first[mono_sec0..].iter().flat_map(|&e| pos[e * 3..e * 3 + 3].iter().copied()).collect();
            self.fd_gradients(&w_sdf, &crate::field::central_difference_probes(&pts, self.fd_step()))
        } else {
            Vec::new()
        };
        let lam_md = mc.depth_weight / mono.depth_groups.max(1) as f32;
        let lam_mn = mc.normal_weight / mono.normal_rays.max(1) as f32;
        let per = (RAY_CHUNK / p2.max(1)).max(1) * p2.max(1);
        let chunks: Vec<(usize, usize)> = (0..n_plain)
            .step_by(RAY_CHUNK)
            .map(|a| (a, (a + RAY_CHUNK).min(n_plain)))
            .chain((n_plain..n_mono0).step_by(per).map(|a| (a, (a + per).min(n_mono0))))
            .chain(
                (n_mono0..n_rays).step_by(mc.rays_per_group.max(1)).map(|a| (a, (a + mc.rays_per_group).min(n_rays))),
            )
            .collect();
        let parts: Vec<Chunk> = chunks
            .par_iter()
            .map_init(FieldWs::default, |ws, &(ra, rb)| {
                let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
                let (sa, sb) = (sec_off[ra], sec_off[rb]);
                let mut ch = Chunk {
                    g_sdf: vec![0.0; field.sdf_mlp.grad_len()],
                    g_col: vec![0.0; field.color_mlp.grad_len()],
                    g_env: vec![0.0; env_len],
                    ..Default::default()
                };
                ch.d_feat = vec![0.0; (eb - ea) * fd_dim];
                let inv = 1.0 / (3 * n_rays) as f32;
                let ray_dirs = &rays.directions[ra * 3..rb * 3];
                if eb == ea {
                    // Rays that miss the box see only the background.
                    if let Some(e) = &field.environment {
                        let bg = e.eval(ray_dirs);
                        let d = ch.color_l1(&bg, &rays.colors[ra * 3..rb * 3], inv);
                        e.backward(ray_dirs, &bg, &d, &mut ch.g_env);
                    }
                    return ch;
                }
                let out = field.sdf_forward(&w_sdf, &pos[ea * 3..eb * 3], ws).to_vec();
                let od = 1 + g_dim;
                let sdf: Vec<f32> = (0..eb - ea).map(|i| out[i * od]).collect();
                let local_ends: Vec<u32> = ends[ra..=rb].iter().map(|e| e - ea as u32).collect();
                let alpha = neus::alphas(&local_ends, &sdf, s);
                // Colour inputs: each section's first point.
                let firsts: Vec<usize> = sec_first[sa..sb].iter().map(|e| e - ea).collect();
                let geo: Vec<f32> =
                    firsts.iter().flat_map(|&i| out[i * od + 1..(i + 1) * od].iter().copied()).collect();
                let dirs: Vec<f32> = firsts
                    .iter()
                    .flat_map(|&i| rays.directions[ray_of_end[ea + i] * 3..ray_of_end[ea + i] * 3 + 3].iter().copied())
                    .collect();
                let p_col: Vec<f32> =
                    firsts.iter().flat_map(|&i| pos[(ea + i) * 3..(ea + i) * 3 + 3].iter().copied()).collect();
                let rgb = field.color_forward(&w_col, &geo, &dirs, &p_col, ws).to_vec();
                let t_mid: Vec<f32> = firsts.iter().map(|&i| 0.5 * (ts[ea + i] + ts[ea + i + 1])).collect();
                let sec_local: Vec<u32> = sec_off[ra..=rb].iter().map(|o| (o - sa) as u32).collect();
                let mut r_out = render_alpha(&sec_local, &t_mid, &alpha, &rgb, &opts);
                let bg = field.environment.as_ref().map(|e| e.eval(ray_dirs));
                if let Some(bg) = &bg {
                    environment::composite(&mut r_out.color, &r_out.opacity, bg, opts.background);
                }
                if lam_curv > 0.0 {
                    for k in ra..rb {
                        let wk = &r_out.weights[sec_local[k - ra] as usize..sec_local[k - ra + 1] as usize];
                        let op: f32 = wk.iter().sum();
                        if op < 0.5 {
                            continue;
                        }
                        let (mut u, mut j) = (eik_pick[k] * op, 0);
                        while j + 1 < wk.len() && u > wk[j] {
                            u -= wk[j];
                            j += 1;
                        }
                        let tm = t_mid[sec_local[k - ra] as usize + j];
                        ch.surface_points.extend((0..3).map(|a| ro[3 * k + a] + tm * rd[3 * k + a]));
                    }
                }
                // L1 on colour (mean over the batch's values).
                let dcol = ch.color_l1(&r_out.color, &rays.colors[ra * 3..rb * 3], inv);
                // Depth consistency on the patches in this chunk.
                let mut ddepth = vec![0.0f32; rb - ra];
                if rb > n_plain && n_active > 0 && !on_crossings {
                    for start in (ra.max(n_plain)..rb).step_by(p2) {
                        let Some(cos) = &patch_cos[(start - n_plain) / p2] else { continue };
                        let local = start - ra..start - ra + p2;
                        let (l, g) = crate::depth::patch_loss(cfg.depth.variant, &r_out.depth[local.clone()], cos);
                        ch.depth += l as f64;
                        for (d, gi) in ddepth[local].iter_mut().zip(g) {
                            *d = lam_d * gi;
                        }
                    }
                }
                for k in ra..rb.min(sensor_t.len()) {
                    if let Some(t) = sensor_t[k] {
                        let e = r_out.depth[k - ra] - t;
                        ch.sensor_depth += e.abs() as f64;
                        ddepth[k - ra] += lam_z * e.signum();
                    }
                }
                let mut d_w = Vec::new();
                if ra >= n_mono0 {
                    let z: Vec<f32> = (ra..rb).map(|k| r_out.depth[k - ra] * rays.z_scales[k]).collect();
                    let with_depth: Vec<usize> =
                        (0..rb - ra).filter(|&i| mono.depth[ra + i - n_mono0].is_some()).collect();
                    if mc.depth_weight > 0.0 && with_depth.len() >= 3 {
                        let pred: Vec<f32> = with_depth.iter().map(|&i| z[i]).collect();
                        let cue: Vec<f32> = with_depth.iter().filter_map(|&i| mono.depth[ra + i - n_mono0]).collect();
                        let (l, g) = crate::mono::ssi_depth_loss(&pred, &cue);
                        ch.mono_depth += l as f64;
                        for (&i, gi) in with_depth.iter().zip(g) {
                            ddepth[i] += lam_md * gi * rays.z_scales[ra + i];
                        }
                    }
                    if !mono_g.is_empty() {
                        d_w = vec![0.0f32; sb - sa];
                        for k in ra..rb {
                            let Some(cue) = mono.normal[k - n_mono0] else { continue };
                            let secs = sec_off[k] - sa..sec_off[k + 1] - sa;
                            let g0 = sa + secs.start - mono_sec0;
                            let r = self.scene().frames[rays.frames[k] as usize].pose.rotation.as_mat3();
                            let (l, dw, dg) = crate::mono::ray_normal_loss(
                                &r_out.weights[secs.clone()],
                                &mono_g[g0 * 3..(g0 + secs.len()) * 3],
                                r,
                                cue,
                            );
                            ch.mono_normal += l as f64;
                            for (j, (w, g)) in secs.zip(dw.iter().zip(dg.chunks(3))) {
                                d_w[j] = lam_mn * w;
                                if r_out.weights[j] > 0.0 {
                                    ch.mono_d_g.push((sa + j - mono_sec0, [g[0], g[1], g[2]].map(|v| lam_mn * v)));
                                }
                            }
                        }
                    }
                }
                let d_op = match (&field.environment, &bg) {
                    (Some(e), Some(bg)) => {
                        let (d_op, d_bg) = environment::composite_backward(&dcol, &r_out.opacity, bg, opts.background);
                        e.backward(ray_dirs, bg, &d_bg, &mut ch.g_env);
                        Some(d_op)
                    }
                    _ => None,
                };
                let rg = RenderGrads {
                    color: Some(&dcol),
                    depth: Some(&ddepth),
                    weights: (!d_w.is_empty()).then_some(&d_w[..]),
                    opacity: d_op.as_deref(),
                };
                let sg = render_alpha_backward(&sec_local, &t_mid, &alpha, &rgb, &opts, &rg);
                let mut d_alpha = sg.opacity;
                let mut d_rgb = sg.color;
                // L_σ: L1 between SDF and prior alphas where the prior is convincing.
                for j in 0..sb - sa {
                    let w = prior_w[sa + j];
                    if w > 0.0 {
                        let e = alpha[j] - prior_alpha[sa + j];
                        ch.sigma += (w * e.abs()) as f64;
                        d_alpha[j] += lam_s * w * e.signum() / n_sup;
                    }
                    if let Some(c) = prior_rgb[sa + j] {
                        for a in 0..3 {
                            let e = rgb[j * 3 + a] - c[a];
                            ch.color += e.abs() as f64;
                            d_rgb[j * 3 + a] += lam_c * e.signum() / (3.0 * n_occ);
                        }
                    }
                }
                let mut d_sdf = vec![0.0f32; eb - ea];
                let ds = neus::alphas_backward(&local_ends, &sdf, s, &d_alpha, &mut d_sdf);
                ch.d_log_s = (ds * s) as f64;
                let mut d_geo = vec![0.0f32; (sb - sa) * g_dim];
                field.color_backward(&w_col, &d_rgb, ws, &mut ch.g_col, &mut d_geo);
                let mut d_out = vec![0.0f32; (eb - ea) * od];
                for i in 0..eb - ea {
                    d_out[i * od] = d_sdf[i];
                }
                for (j, &i) in firsts.iter().enumerate() {
                    for g in 0..g_dim {
                        d_out[i * od + 1 + g] += d_geo[j * g_dim + g];
                    }
                }
                // The colour pass used its own workspace, so the SDF pass's is still intact.
                field.sdf_backward(&w_sdf, &d_out, ws, &mut ch.g_sdf, &mut ch.d_feat);
                ch
            })
            .collect();
        // Eikonal: one random point per ray and one random point of the box per ray.
        let h = self.fd_step();
        let mut eik_pts = Vec::with_capacity(n_rays * 6);
        for r in 0..n_rays {
            let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
            if b > a {
                let i = a + ((eik_pick[r] * (b - a) as f32) as usize).min(b - a - 1);
                eik_pts.extend_from_slice(&pos[i * 3..i * 3 + 3]);
            }
            for a in 0..3 {
                eik_pts.push(self.bbox.min[a] + eik_box[r * 3 + a] * (self.bbox.max[a] - self.bbox.min[a]));
            }
        }
        let (eik_loss, _, mut eik_probes, mut eik_feat, mut eik_g) =
            self.eikonal(&w_sdf, &eik_pts, h, cfg.lambda_eikonal, 0.0);
        // Curvature: at points on the surface, where a room's SDF is smooth (a distance
        // field bends sharply far from it, on the medial axis of the room).
        let mut curv_loss = 0.0;
        if lam_curv > 0.0 {
            let sp: Vec<f32> = parts.iter().flat_map(|p| p.surface_points.iter().copied()).collect();
            if !sp.is_empty() {
                let (_, c, probes, feat, g) = self.eikonal(&w_sdf, &sp, h, 0.0, lam_curv);
                curv_loss = c;
                eik_probes.extend(probes);
                eik_feat.extend(feat);
                engine::parallel::add_assign(&mut eik_g, &g);
            }
        }
        let (cam_loss, cam_pts, cam_feat, cam_g) = self.camera_free_space(&w_sdf);
        eik_probes.extend(cam_pts);
        eik_feat.extend(cam_feat);
        let (sweep_loss, sweep_pts, sweep_feat, sweep_g) = self.sweep_point_loss(&w_sdf, &sweep_pick);
        eik_probes.extend(sweep_pts);
        eik_feat.extend(sweep_feat);
        engine::parallel::add_assign(&mut eik_g, &sweep_g);
        let (photo_loss, photo_pts, photo_feat, photo_g, n_photo) = self.photometric_loss(&w_sdf, &photo_pairs);
        eik_probes.extend(photo_pts);
        eik_feat.extend(photo_feat);
        engine::parallel::add_assign(&mut eik_g, &photo_g);
        let (crossing_loss, cross_pts, cross_feat, cross_g) =
            self.crossing_depth_loss(&w_sdf, &crossing_patches, patch_cos.len());
        eik_probes.extend(cross_pts);
        eik_feat.extend(cross_feat);
        engine::parallel::add_assign(&mut eik_g, &cross_g);
        // `+mono` normals: the backward through the central differences, at the sections
        // that carried rendering weight.
        let mono_d_g: Vec<(usize, [f32; 3])> = parts.iter().flat_map(|p| p.mono_d_g.iter().copied()).collect();
        let mut g_sdf = eik_g;
        if !mono_d_g.is_empty() {
            let pts: Vec<f32> = mono_d_g
                .iter()
                .flat_map(|&(j, _)| {
                    let e = sec_first[mono_sec0 + j];
                    [pos[e * 3], pos[e * 3 + 1], pos[e * 3 + 2]]
                })
                .collect();
            let probes = crate::field::central_difference_probes(&pts, h);
            let (_, _, feat, g) = self.probe_pass(&w_sdf, &probes, |i, _, _| (mono_d_g[i].1, 0.0));
            eik_probes.extend(probes);
            eik_feat.extend(feat);
            engine::parallel::add_assign(&mut g_sdf, &g);
        }
        // Reduce.
        engine::parallel::add_assign(&mut g_sdf, &cam_g);
        let mut g_col = vec![0.0f32; self.field.color_mlp.grad_len()];
        let mut g_env = vec![0.0f32; env_len];
        let (mut l1, mut sse, mut sig, mut col, mut dls, mut dep, mut sdep) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut mdep, mut mnor) = (0.0f64, 0.0f64);
        let mut d_feat = Vec::with_capacity(pos.len() / 3 * fd_dim + eik_feat.len());
        for p in parts {
            engine::parallel::add_assign(&mut g_sdf, &p.g_sdf);
            engine::parallel::add_assign(&mut g_col, &p.g_col);
            engine::parallel::add_assign(&mut g_env, &p.g_env);
            l1 += p.rgb_l1;
            sse += p.sse;
            sig += p.sigma;
            col += p.color;
            dls += p.d_log_s;
            dep += p.depth;
            sdep += p.sensor_depth;
            mdep += p.mono_depth;
            mnor += p.mono_normal;
            d_feat.extend(p.d_feat);
        }
        d_feat.extend(eik_feat);
        let mut all_pos = pos;
        all_pos.extend(eik_probes);
        let mut g_grid = vec![0.0f32; self.field.encoder.params().len()];
        self.field.grid_backward(&all_pos, &d_feat, &mut g_grid);
        let g_sdf_p = self.field.sdf_mlp.param_gradient(&g_sdf);
        let g_col_p = self.field.color_mlp.param_gradient(&g_col);
        let rgb = (l1 / (3 * n_rays.max(1)) as f64) as f32;
        let sigma = (sig / n_sup as f64) as f32;
        let color = (col / (3.0 * n_occ as f64)) as f32;
        let depth = if on_crossings { crossing_loss } else { (dep / n_patches.max(1) as f64) as f32 };
        let sensor_depth = (sdep / n_sensor.max(1) as f64) as f32;
        let mono_depth = (mdep / mono.depth_groups.max(1) as f64) as f32;
        let mono_normal = (mnor / mono.normal_rays.max(1) as f64) as f32;
        let loss = rgb
            + lam_s * sigma
            + lam_c * color
            + cfg.lambda_eikonal * eik_loss
            + lam_curv * curv_loss
            + cfg.depth.weight * depth
            + cfg.sensor_depth.weight * sensor_depth
            + cfg.camera_free_space * cam_loss
            + sp.weight * sweep_loss
            + cfg.multiview.photometric * photo_loss
            + mc.depth_weight * mono_depth
            + mc.normal_weight * mono_normal;
        let finite = loss.is_finite()
            && dls.is_finite()
            && g_grid.iter().chain(&g_sdf_p).chain(&g_col_p).chain(&g_env).all(|v| v.is_finite());
        let mut log = StepLog {
            step: self.step + 1,
            loss,
            rgb,
            psnr: render::losses::psnr((sse / (3 * n_rays.max(1)) as f64) as f32),
            sigma,
            color,
            eikonal: eik_loss,
            curvature: curv_loss,
            lambda_sigma: lam_s,
            lambda_color: lam_c,
            s,
            rolled_back: false,
            multiview_rays: mv_added,
            multiview_candidates: mv_cand,
            multiview_photometric: photo_loss,
            multiview_photometric_pairs: n_photo,
            depth,
            depth_patches: n_active,
            sensor_depth,
            sensor_depth_rays: n_sensor,
            camera_free_space: cam_loss,
            sweep_points: sweep_loss,
            sweep_points_total: n_sweep,
            mono_depth,
            mono_normal,
            mono_rays: n_rays - n_mono0,
        };
        if !finite {
            self.roll_back();
            log.rolled_back = true;
            self.step += 1;
            return Ok(log);
        }
        let f = &mut self.field;
        let [o0, o1, o2, o3, o4] = &mut self.opt;
        o0.step(f.encoder.params_mut(), &g_grid);
        if let Some(e) = &mut f.environment {
            o4.step(&mut e.coeffs, &g_env);
        }
        o1.step(&mut f.sdf_mlp.params, &g_sdf_p);
        o2.step(&mut f.color_mlp.params, &g_col_p);
        let mut ls = [f.log_s];
        o3.step(&mut ls, &[dls as f32]);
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
        Ok(log)
    }

    fn roll_back(&mut self) {
        self.lr_scale *= 0.5;
        if let Some((f, o)) = self.good.clone() {
            self.field = f;
            self.opt = o;
        }
        // The restored optimisers carry the rates of their time: scale them to the new rate.
        let fresh = adams(&self.field, &self.config, 0, self.lr_scale);
        for (o, f) in self.opt.iter_mut().zip(&fresh) {
            o.lr = f.lr;
        }
    }

    /// Prior targets per section: alpha at the section's length, supervision weight of
    /// L_σ, and the prior colour where the prior is confidently occupied (L_c).
    #[allow(clippy::too_many_arguments)]
    fn prior_targets(
        &self,
        pos: &[f32],
        ts: &[f32],
        sec_first: &[usize],
        ray_of_end: &[usize],
        dirs: &[f32],
        lam_s: f32,
        lam_c: f32,
    ) -> (Vec<f32>, Vec<f32>, Vec<Option<[f32; 3]>>) {
        let n = sec_first.len();
        let Some(prior) = self.prior.filter(|_| lam_s > 0.0 || lam_c > 0.0) else {
            return (vec![0.0; n], vec![0.0; n], vec![None; n]);
        };
        let mids: Vec<f32> = sec_first
            .iter()
            .flat_map(|&e| (0..3).map(move |a| 0.5 * (pos[e * 3 + a] + pos[(e + 1) * 3 + a])))
            .collect();
        let sigma = prior.density(&mids);
        let ds = prior.field.config.distance_scale;
        let mut alpha = Vec::with_capacity(n);
        let mut w = Vec::with_capacity(n);
        let mut occupied = Vec::new();
        for (j, &e) in sec_first.iter().enumerate() {
            let delta = ts[e + 1] - ts[e];
            alpha.push(1.0 - (-sigma[j] * ds * delta).exp());
            let a_ref = 1.0 - (-sigma[j] * ds * prior.step).exp();
            w.push(if a_ref > self.config.sigma_occupied_alpha {
                occupied.push(j);
                1.0
            } else if a_ref < self.config.sigma_empty_alpha && !self.sweep_cells.contains(&mids[j * 3..j * 3 + 3]) {
                0.5
            } else {
                0.0
            });
        }
        let mut rgb = vec![None; n];
        if lam_c > 0.0 && !occupied.is_empty() {
            let p: Vec<f32> = occupied.iter().flat_map(|&j| mids[j * 3..j * 3 + 3].to_vec()).collect();
            let d: Vec<f32> = occupied
                .iter()
                .flat_map(|&j| {
                    let r = ray_of_end[sec_first[j]];
                    dirs[r * 3..r * 3 + 3].to_vec()
                })
                .collect();
            let c = prior.color(&p, &d);
            for (k, &j) in occupied.iter().enumerate() {
                rgb[j] = Some([c[k * 3], c[k * 3 + 1], c[k * 3 + 2]]);
            }
        }
        if lam_s <= 0.0 {
            w.iter_mut().for_each(|v| *v = 0.0);
        }
        (alpha, w, rgb)
    }

    /// Free space at the cameras: the hinge `max(0, m − f(c))` at every training camera
    /// centre `c` (mean, weighted by `camera_free_space`). A camera whose SDF is negative
    /// sits inside the solid; the surface around it is then one its rays leave, which
    /// NeuS renders transparent, so no image term ever removes it and the mesh keeps a
    /// sheet over the camera. Returns the mean hinge, the points, their feature
    /// gradients and the SDF MLP's gradient.
    fn camera_free_space(&self, w: &[f32]) -> (f32, Vec<f32>, Vec<f32>, Vec<f32>) {
        let lam = self.config.camera_free_space;
        let margin = self.config.camera_free_space_margin;
        let pts = &self.camera_points;
        let n = pts.len() / 3;
        let mut g = vec![0.0f32; self.field.sdf_mlp.grad_len()];
        if lam <= 0.0 || n == 0 {
            return (0.0, Vec::new(), Vec::new(), g);
        }
        let od = 1 + self.field.config.geo_features;
        let mut d_feat = vec![0.0f32; n * self.field.encoder.output_dim()];
        let mut ws = FieldWs::default();
        let out = self.field.sdf_forward(w, pts, &mut ws).to_vec();
        let mut loss = 0.0f64;
        let mut d_out = vec![0.0f32; n * od];
        for i in 0..n {
            let e = margin - out[i * od];
            if e > 0.0 {
                loss += e as f64;
                d_out[i * od] = -lam / n as f32;
            }
        }
        self.field.sdf_backward(w, &d_out, &mut ws, &mut g, &mut d_feat);
        ((loss / n as f64) as f32, pts.clone(), d_feat, g)
    }

    /// The sweep points' term at points `pick` of them: the mean of `max(0, |f| − margin)`
    /// ([`crate::sweep`]), the points, their feature gradients and the SDF MLP's gradient,
    /// all already multiplied by the term's weight.
    fn sweep_point_loss(&self, w: &[f32], pick: &[usize]) -> (f32, Vec<f32>, Vec<f32>, Vec<f32>) {
        if pick.is_empty() {
            return (0.0, Vec::new(), Vec::new(), vec![0.0f32; self.field.sdf_mlp.grad_len()]);
        }
        let sp = &self.config.sweep_points;
        let pts: Vec<f32> = pick.iter().flat_map(|&i| self.sweep_points[i * 3..i * 3 + 3].to_vec()).collect();
        let mut f = vec![0.0f32; pick.len()];
        self.field.sdf_with_weights(w, &pts, &mut f);
        let n = pick.len() as f32;
        let terms: Vec<(f32, f32)> = f.iter().map(|&v| crate::sweep::banded_l1(v, sp.margin)).collect();
        let loss = terms.iter().map(|t| t.0 as f64).sum::<f64>() / n as f64;
        let (feat, g) = self.sdf_value_backward(w, &pts, |i| sp.weight * terms[i].1 / n);
        (loss as f32, pts, feat, g)
    }

    /// Eikonal loss mean (|∇f| − 1)² over `pts` with central differences of step `h`, and
    /// (when its weight `lc` > 0) the curvature loss mean |Δf| with the Laplacian from
    /// the same six probes and the point itself, Δf = (Σ± f(x ± h eₐ) − 6 f(x)) / h².
    /// Returns both losses, the positions evaluated (probes, then the points when the
    /// curvature is on), their feature gradients and the SDF MLP's (effective-weight)
    /// gradient, all already multiplied by the weights `lam` and `lc`.
    #[allow(clippy::type_complexity)]
    fn eikonal(&self, w: &[f32], pts: &[f32], h: f32, lam: f32, lc: f32) -> (f32, f32, Vec<f32>, Vec<f32>, Vec<f32>) {
        let n = pts.len() / 3;
        let probes = crate::field::central_difference_probes(pts, h);
        let mut centre = vec![0.0f32; if lc > 0.0 { n } else { 0 }];
        if lc > 0.0 {
            self.field.sdf_with_weights(w, pts, &mut centre);
        }
        let laplacian = |i: usize, sum: f32| (sum - 6.0 * centre[i]) / (h * h);
        let d_lap = |lap: f32| lc * lap.signum() / (n as f32 * h * h);
        let len = |g: [f32; 3]| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-12);
        let (g_fd, sums, mut d_feat, mut g) = self.probe_pass(w, &probes, |i, g, sum| {
            let l = len(g);
            let dg = g.map(|v| lam * 2.0 * (l - 1.0) / l / n as f32 * v);
            (dg, if lc > 0.0 { d_lap(laplacian(i, sum)) } else { 0.0 })
        });
        let loss: f64 = g_fd.chunks(3).map(|g| ((len([g[0], g[1], g[2]]) - 1.0) as f64).powi(2)).sum();
        let mut positions = probes;
        let mut curv = 0.0f64;
        if lc > 0.0 {
            let laps: Vec<f32> = (0..n).map(|i| laplacian(i, sums[i])).collect();
            curv = laps.iter().map(|l| l.abs() as f64).sum();
            let (feat, gm) = self.sdf_value_backward(w, pts, |i| -6.0 * d_lap(laps[i]));
            positions.extend_from_slice(pts);
            d_feat.extend(feat);
            engine::parallel::add_assign(&mut g, &gm);
        }
        let nf = n.max(1) as f64;
        ((loss / nf) as f32, (curv / nf) as f32, positions, d_feat, g)
    }

    /// Backward of a loss on the SDF values at `pts`, `d_f(i)` giving ∂L/∂f of point i:
    /// the points' feature gradients and the SDF MLP's gradient.
    fn sdf_value_backward(&self, w: &[f32], pts: &[f32], d_f: impl Fn(usize) -> f32 + Sync) -> (Vec<f32>, Vec<f32>) {
        let field = &self.field;
        let (od, fd_dim) = (1 + field.config.geo_features, field.encoder.output_dim());
        let parts: Vec<(Vec<f32>, Vec<f32>)> = pts
            .par_chunks(PROBE_CHUNK * 3)
            .enumerate()
            .map_init(FieldWs::default, |ws, (c, p)| {
                let m = p.len() / 3;
                field.sdf_forward(w, p, ws);
                let mut d_out = vec![0.0f32; m * od];
                for i in 0..m {
                    d_out[i * od] = d_f(c * PROBE_CHUNK + i);
                }
                let mut gm = vec![0.0f32; field.sdf_mlp.grad_len()];
                let mut d_feat = vec![0.0f32; m * fd_dim];
                field.sdf_backward(w, &d_out, ws, &mut gm, &mut d_feat);
                (d_feat, gm)
            })
            .collect();
        let mut g = vec![0.0f32; field.sdf_mlp.grad_len()];
        let mut d_feat = Vec::with_capacity(pts.len() / 3 * fd_dim);
        for (d, gm) in parts {
            d_feat.extend(d);
            engine::parallel::add_assign(&mut g, &gm);
        }
        (d_feat, g)
    }

    /// Central-difference SDF gradients at the points whose six probes are `probes`
    /// ([`crate::field::central_difference_probes`], step [`Self::fd_step`]).
    fn fd_gradients(&self, w: &[f32], probes: &[f32]) -> Vec<f32> {
        let h = self.fd_step();
        let od = 1 + self.field.config.geo_features;
        probes
            .par_chunks(PROBE_CHUNK * 18)
            .map_init(FieldWs::default, |ws, pr| {
                let out = self.field.sdf_forward(w, pr, ws);
                (0..pr.len() / 18)
                    .flat_map(|i| {
                        [0, 1, 2].map(|a| (out[(i * 6 + 2 * a) * od] - out[(i * 6 + 2 * a + 1) * od]) / (2.0 * h))
                    })
                    .collect::<Vec<f32>>()
            })
            .flatten()
            .collect()
    }

    /// One pass over the points whose six probes are `probes`: their central-difference
    /// gradients g and probe sums S = Σ± f(x ± h eₐ), and the backward of a loss on them,
    /// `d_g(i, g, S)` giving (∂L/∂g, ∂L/∂S) of point i. Returns the gradients (3 per
    /// point), the sums, the probes' feature gradients (in probe order) and the SDF MLP's
    /// gradient.
    #[allow(clippy::type_complexity)]
    fn probe_pass(
        &self,
        w: &[f32],
        probes: &[f32],
        d_g: impl Fn(usize, [f32; 3], f32) -> ([f32; 3], f32) + Sync,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let h = self.fd_step();
        let field = &self.field;
        let fd_dim = field.encoder.output_dim();
        let od = 1 + field.config.geo_features;
        type Part = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);
        let parts: Vec<Part> = probes
            .par_chunks(PROBE_CHUNK * 18)
            .enumerate()
            .map_init(FieldWs::default, |ws, (c, pr)| {
                let m = pr.len() / 18;
                let out = field.sdf_forward(w, pr, ws).to_vec();
                let mut g_fd = Vec::with_capacity(m * 3);
                let mut sums = Vec::with_capacity(m);
                let mut d_out = vec![0.0f32; m * 6 * od];
                for i in 0..m {
                    let g = [0, 1, 2].map(|a| (out[(i * 6 + 2 * a) * od] - out[(i * 6 + 2 * a + 1) * od]) / (2.0 * h));
                    let sum: f32 = (0..6).map(|k| out[(i * 6 + k) * od]).sum();
                    g_fd.extend_from_slice(&g);
                    sums.push(sum);
                    let (dg, ds) = d_g(c * PROBE_CHUNK + i, g, sum);
                    for a in 0..3 {
                        d_out[(i * 6 + 2 * a) * od] = dg[a] / (2.0 * h) + ds;
                        d_out[(i * 6 + 2 * a + 1) * od] = -dg[a] / (2.0 * h) + ds;
                    }
                }
                let mut gm = vec![0.0f32; field.sdf_mlp.grad_len()];
                let mut d_feat = vec![0.0f32; m * 6 * fd_dim];
                field.sdf_backward(w, &d_out, ws, &mut gm, &mut d_feat);
                (g_fd, sums, d_feat, gm)
            })
            .collect();
        let mut g = vec![0.0f32; field.sdf_mlp.grad_len()];
        let mut g_fd = Vec::with_capacity(probes.len() / 6);
        let mut sums = Vec::with_capacity(probes.len() / 18);
        let mut d_feat = Vec::with_capacity(probes.len() / 3 * fd_dim);
        for (gf, sm, d, gm) in parts {
            g_fd.extend(gf);
            sums.extend(sm);
            d_feat.extend(d);
            engine::parallel::add_assign(&mut g, &gm);
        }
        (g_fd, sums, d_feat, g)
    }

    /// Renders one frame (any index): colour (H·W × 3), z-depth in world units where the
    /// opacity is above 0.5 (else 0), opacity, and the target colours.
    pub fn render_frame(&self, index: usize) -> Result<crate::FrameRender, TrainError> {
        let rays = self.sampler.frame_rays(index)?;
        let n = rays.len();
        let jitter = vec![0.5f32; n];
        let (ends, ts) = self.ray_points(&rays.origins, &rays.directions, &jitter);
        let w_sdf = self.field.sdf_mlp.effective_weights();
        let w_col = self.field.color_mlp.effective_weights();
        let s = self.field.s();
        let opts = RenderOptions::default().with_background(self.background);
        let scale = self.scene().normalization.scale as f32;
        let g_dim = self.field.config.geo_features;
        let od = 1 + g_dim;
        let chunks: Vec<(usize, usize)> = (0..n).step_by(RAY_CHUNK).map(|a| (a, (a + RAY_CHUNK).min(n))).collect();
        let parts: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWs::default, |ws, &(ra, rb)| {
                let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
                let mut pos = Vec::with_capacity((eb - ea) * 3);
                let mut firsts = Vec::new();
                let mut sec_local = vec![0u32];
                let mut dirs = Vec::new();
                let mut t_mid = Vec::new();
                for r in ra..rb {
                    let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                    for e in a..b {
                        for k in 0..3 {
                            pos.push(rays.origins[3 * r + k] + ts[e] * rays.directions[3 * r + k]);
                        }
                        if e + 1 < b {
                            firsts.push(e - ea);
                            dirs.extend_from_slice(&rays.directions[3 * r..3 * r + 3]);
                            t_mid.push(0.5 * (ts[e] + ts[e + 1]));
                        }
                    }
                    sec_local.push(firsts.len() as u32);
                }
                let ray_dirs = &rays.directions[ra * 3..rb * 3];
                if pos.is_empty() {
                    let c: Vec<f32> = match &self.field.environment {
                        Some(e) => e.eval(ray_dirs),
                        None => (ra..rb).flat_map(|_| self.background).collect(),
                    };
                    return (c, vec![0.0; rb - ra], vec![0.0; rb - ra]);
                }
                let out = self.field.sdf_forward(&w_sdf, &pos, ws).to_vec();
                let sdf: Vec<f32> = (0..eb - ea).map(|i| out[i * od]).collect();
                let local_ends: Vec<u32> = ends[ra..=rb].iter().map(|e| e - ea as u32).collect();
                let alpha = neus::alphas(&local_ends, &sdf, s);
                let geo: Vec<f32> =
                    firsts.iter().flat_map(|&i| out[i * od + 1..(i + 1) * od].iter().copied()).collect();
                let p_col: Vec<f32> = firsts.iter().flat_map(|&i| pos[i * 3..i * 3 + 3].iter().copied()).collect();
                let rgb = self.field.color_forward(&w_col, &geo, &dirs, &p_col, ws).to_vec();
                let mut r_out = render_alpha(&sec_local, &t_mid, &alpha, &rgb, &opts);
                if let Some(e) = &self.field.environment {
                    environment::composite(&mut r_out.color, &r_out.opacity, &e.eval(ray_dirs), opts.background);
                }
                let depth = (0..rb - ra)
                    .map(|k| {
                        let o = r_out.opacity[k];
                        if o > 0.5 {
                            r_out.depth[k] / o / scale * rays.z_scales[ra + k]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                (r_out.color, depth, r_out.opacity)
            })
            .collect();
        let mut fr = crate::FrameRender { target: rays.colors.clone(), ..Default::default() };
        for (c, d, o) in parts {
            fr.color.extend(c);
            fr.depth.extend(d);
            fr.opacity.extend(o);
        }
        Ok(fr)
    }

    /// Marching cubes of the SDF over the scene box at `res` points along its longest side;
    /// vertices in the world frame, optionally coloured.
    pub fn mesh(&self, res: usize, colors: bool) -> Result<geom::TriMesh, mesh::MeshError> {
        crate::extract_mesh(&self.field, &self.scene().normalization, res, colors)
    }

    /// Writes the full training state atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut t = Tensors::default();
        self.field.write_tensors(&mut t);
        t.insert_adam_moments(&self.opt);
        t.metadata.insert("step".into(), self.step.to_string());
        t.metadata.insert("rng".into(), self.rng.state().to_string());
        t.metadata.insert("lr_scale".into(), self.lr_scale.to_string());
        t.metadata.insert("config".into(), self.config.to_toml());
        t.metadata.insert("scene".into(), self.scene().fingerprint());
        t.metadata.insert("with_prior".into(), self.prior.is_some().to_string());
        t.metadata.insert("last_step".into(), serde_json::to_string(&self.last).unwrap_or_default());
        self.ledger.write(&mut t);
        t.save(path)?;
        Ok(())
    }

    /// Restores a state written by [`Trainer::save_checkpoint`].
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        let t = Tensors::load(path)?;
        let meta = |k: &str| {
            t.metadata
                .get(k)
                .cloned()
                .ok_or_else(|| TrainError::Invalid(format!("{}: checkpoint lacks '{k}'", path.display())))
        };
        let bad = |k: &str| TrainError::Invalid(format!("{}: checkpoint field '{k}' is not a number", path.display()));
        // What the checkpoint was made with must be what this run is asked to do (older
        // checkpoints lack the scene and prior keys and are not checked on those).
        let refuse = |what: String| {
            TrainError::Invalid(format!(
                "{}: the checkpoint was made with {what}; remove it or run with the same options",
                path.display()
            ))
        };
        let cfg = SurfaceConfig::from_toml(&meta("config")?, &format!("{}: checkpoint config", path.display()))
            .map_err(TrainError::Invalid)?;
        if cfg != self.config {
            return Err(refuse("a different configuration".into()));
        }
        if let Some(both) = self.scene().fingerprint_mismatch(t.metadata.get("scene").map(String::as_str)) {
            return Err(refuse(format!("another scene or downscale ({both})")));
        }
        if let Some(w) = t.metadata.get("with_prior") {
            if *w != self.prior.is_some().to_string() {
                return Err(refuse(if self.prior.is_some() { "no prior".into() } else { "a prior".into() }));
            }
        }
        self.field.read_tensors(&t, path)?;
        self.step = meta("step")?.parse().map_err(|_| bad("step"))?;
        self.rng = Rng::from_state(meta("rng")?.parse().map_err(|_| bad("rng"))?);
        self.lr_scale = meta("lr_scale")?.parse().map_err(|_| bad("lr_scale"))?;
        self.opt = adams(&self.field, &self.config, self.step, self.lr_scale);
        t.read_adam_moments(&mut self.opt, path)?;
        self.ledger = engine::checkpoint::RunLedger::read(&t, path)?;
        // Only reported, never trained on: an unreadable record reads as empty.
        self.last = t.metadata.get("last_step").and_then(|text| serde_json::from_str(text).ok()).unwrap_or_default();
        self.set_active_levels();
        self.good = Some((self.field.clone(), self.opt.clone()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::FineSampler;

    /// The built-in room seen from `views` cameras of `width` × `height` pixels.
    fn room(views: usize, width: u32, height: u32) -> Scene {
        let mut sc = synth::SynthConfig::room();
        sc.views = views;
        sc.width = width;
        sc.height = height;
        synth::generate(&sc).to_scene()
    }

    /// A two-view 8 × 6 room: enough for a trainer whose terms are checked at points of
    /// the test's own.
    fn tiny_room() -> Scene {
        room(2, 8, 6)
    }

    /// Random hash-grid parameters, so that every level of the field has structure.
    fn randomise_grid(t: &mut Trainer, rng: &mut Rng) {
        for v in t.field.encoder.params_mut() {
            *v = 0.05 * (2.0 * rng.uniform() - 1.0);
        }
    }

    /// The parameters a check of an SDF term perturbs: the hash grid's, then the SDF MLP's
    /// effective weights; and how many of them are the grid's.
    fn checked_params(t: &Trainer) -> (Vec<f32>, usize) {
        let mut p = t.field.encoder.params().to_vec();
        let ng = p.len();
        p.extend(t.field.sdf_mlp.effective_weights());
        (p, ng)
    }

    /// A term's gradient in [`checked_params`] from its positions, their feature gradients
    /// and its SDF MLP gradient, scaled by the check's output weight `r`.
    fn checked_gradient(t: &Trainer, positions: &[f32], d_feat: &[f32], g_mlp: Vec<f32>, r: f32) -> Vec<f32> {
        let mut g = vec![0.0f32; t.field.encoder.params().len()];
        t.field.grid_backward(positions, d_feat, &mut g);
        g.extend(g_mlp);
        g.iter().map(|v| v * r).collect()
    }

    /// The eikonal and curvature terms (central differences of the SDF, then a loss on
    /// them) against finite differences in the hash-grid parameters and the SDF MLP's
    /// weights; and the Laplacian of the central differences is exact on a quadratic.
    #[test]
    fn eikonal_and_curvature_backward_match_finite_differences() {
        let scene = tiny_room();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.lambda_eikonal = 0.3;
        cfg.lambda_curvature = 0.01;
        let mut t = Trainer::new(&scene, cfg, None, 5).unwrap();
        let mut rng = Rng::new(9);
        randomise_grid(&mut t, &mut rng);
        let (params, ng) = checked_params(&t);
        let pts: Vec<f32> = (0..24).map(|_| 1.6 * rng.uniform() - 0.8).collect();
        let h = 0.04;
        let (_, curv, ..) = t.eikonal(&params[ng..], &pts, h, 0.3, 0.01);
        assert!(curv > 0.0, "a random field is curved: {curv}");
        let cell = std::cell::RefCell::new(t);
        let eval = |p: &[f32], _: &[f32]| {
            let mut t = cell.borrow_mut();
            t.field.encoder.params_mut().copy_from_slice(&p[..ng]);
            let (le, lc) = (t.config.lambda_eikonal, t.config.lambda_curvature);
            let (eik, curv, ..) = t.eikonal(&p[ng..], &pts, h, le, lc);
            vec![le * eik + lc * curv]
        };
        let analytic = |p: &[f32], _: &[f32], r: &[f32]| {
            let mut t = cell.borrow_mut();
            t.field.encoder.params_mut().copy_from_slice(&p[..ng]);
            let (le, lc) = (t.config.lambda_eikonal, t.config.lambda_curvature);
            let (_, _, positions, d_feat, g_mlp) = t.eikonal(&p[ng..], &pts, h, le, lc);
            (checked_gradient(&t, &positions, &d_feat, g_mlp, r[0]), Vec::new())
        };
        let tol = engine::gradcheck::Tolerance { h: 2e-3, rtol: 5e-2, atol: 5e-3, max_params: 64 };
        // Each term alone, then both.
        for (le, lc) in [(0.3, 0.0), (0.0, 0.01), (0.3, 0.01)] {
            cell.borrow_mut().config.lambda_eikonal = le;
            cell.borrow_mut().config.lambda_curvature = lc;
            let name = format!("eikonal {le} + curvature {lc}");
            let report = engine::gradcheck::check(&name, &params, &[], eval, analytic, tol).unwrap();
            println!("{name}: {report:?}");
            assert!(report.checked >= 40, "{report:?}");
        }

        // On f = x² + 2y² − z² + xy (Δf = 4) the central-difference Laplacian is exact.
        let q = |p: [f32; 3]| p[0] * p[0] + 2.0 * p[1] * p[1] - p[2] * p[2] + p[0] * p[1];
        let x = [0.3f32, -0.2, 0.1];
        let probes = crate::field::central_difference_probes(&x, 0.05);
        let sum: f32 = probes.chunks(3).map(|p| q([p[0], p[1], p[2]])).sum();
        assert!(((sum - 6.0 * q(x)) / (0.05 * 0.05) - 4.0).abs() < 1e-2);
    }

    /// The sweep points' banded L1 on the SDF values against finite differences in the
    /// hash-grid parameters and the SDF MLP's weights, with points inside and outside the
    /// dead band.
    #[test]
    fn sweep_point_backward_matches_finite_differences() {
        let scene = tiny_room();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.sweep_points.weight = 0.7;
        cfg.sweep_points.margin = 0.02;
        let mut t = Trainer::new(&scene, cfg, None, 5).unwrap();
        let mut rng = Rng::new(11);
        randomise_grid(&mut t, &mut rng);
        // Points of our own: a few at the initial sphere's surface (|f| small), most off it.
        t.sweep_points = (0..30).map(|_| 1.6 * rng.uniform() - 0.8).collect();
        let pick: Vec<usize> = vec![0, 3, 3, 7, 9, 1, 5];
        let (params, ng) = checked_params(&t);
        let (loss, ..) = t.sweep_point_loss(&params[ng..], &pick);
        assert!(loss > 0.0, "random points lie off the zero level: {loss}");
        let weight = t.config.sweep_points.weight;
        check_point_term("sweep points", t, weight, |t, w| t.sweep_point_loss(w, &pick));
    }

    /// Checks a term on SDF values at points against central differences in the hash-grid
    /// parameters and the SDF MLP's weights: `term(trainer, mlp_weights)` gives the
    /// unweighted loss, the points, their feature gradients and the MLP's gradient (those
    /// already multiplied by `weight`). The term must also move the field (some analytic
    /// gradient above 1e-3), so that a zero backward cannot pass.
    fn check_point_term(
        name: &str,
        t: Trainer,
        weight: f32,
        term: impl Fn(&Trainer, &[f32]) -> (f32, Vec<f32>, Vec<f32>, Vec<f32>),
    ) {
        let (params, ng) = checked_params(&t);
        let cell = std::cell::RefCell::new(t);
        let eval = |p: &[f32], _: &[f32]| {
            let mut t = cell.borrow_mut();
            t.field.encoder.params_mut().copy_from_slice(&p[..ng]);
            vec![weight * term(&t, &p[ng..]).0]
        };
        let analytic = |p: &[f32], _: &[f32], r: &[f32]| {
            let mut t = cell.borrow_mut();
            t.field.encoder.params_mut().copy_from_slice(&p[..ng]);
            let (_, positions, d_feat, g_mlp) = term(&t, &p[ng..]);
            (checked_gradient(&t, &positions, &d_feat, g_mlp, r[0]), Vec::new())
        };
        let largest = analytic(&params, &[], &[1.0]).0.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(largest > 1e-3, "{name}: the term moves the field, largest gradient {largest}");
        let tol = engine::gradcheck::Tolerance { h: 1e-3, rtol: 5e-2, atol: 5e-3, max_params: 64 };
        let report = engine::gradcheck::check(name, &params, &[], eval, analytic, tol).unwrap();
        println!("{report:?}");
        assert!(report.checked >= 40, "{report:?}");
    }

    /// The multi-view photometric term against finite differences in the hash-grid
    /// parameters and the SDF MLP's weights. Its crossings are re-found at every
    /// evaluation (Newton steps from the given ones), so this checks the implicit
    /// derivative −ρ′·g′/f′ of the crossing's position as well as the point-value backward.
    #[test]
    fn photometric_backward_matches_finite_differences() {
        let scene = eight_view_room();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.multiview.enabled = true;
        cfg.multiview.photometric = 0.8;
        cfg.multiview.photometric_blur = 1.5;
        let mut t = Trainer::new(&scene, cfg, None, 5).unwrap();
        let mut rng = Rng::new(13);
        randomise_grid(&mut t, &mut rng);
        let f0 = t.sampler.train_frames().iter().copied().find(|&f| !t.sources.of_frame[f].is_empty()).unwrap();
        let k = scene.frames[f0].intrinsics;
        let pixels: Vec<[u32; 2]> = (0..k.height).flat_map(|r| (0..k.width).map(move |c| [c, r])).collect();
        let rays = t.sampler.rays_at(f0, &pixels).unwrap();
        let hits = t.crossings(&rays.origins, &rays.directions);
        let grey = t.grey[f0].as_ref().expect("the term is on: the frames' grey levels exist");
        let pairs: Vec<crate::multiview::photometric::Pair> = hits
            .iter()
            .enumerate()
            .flat_map(|(r, h)| t.sources.of_frame[f0].iter().map(move |&s| (r, h, s)))
            .filter_map(|(r, h, source)| {
                let [c, row] = rays.pixels[r];
                Some(crate::multiview::photometric::Pair {
                    origin: rays.origin(r),
                    dir: rays.direction(r),
                    t: (*h)?,
                    source,
                    reference: grey.sample(glam::DVec2::new(c as f64 + 0.5, row as f64 + 0.5))?,
                })
            })
            .collect();
        let (params, ng) = checked_params(&t);
        let (loss, _, _, _, kept) = t.photometric_loss(&params[ng..], &pairs);
        println!("{} pairs, {kept} kept, loss {loss}", pairs.len());
        assert!(kept >= 10 && loss > 0.0, "{kept} pairs kept, loss {loss}");
        let weight = t.config.multiview.photometric;
        check_point_term("photometric", t, weight, |t, w| {
            let (l, positions, d_feat, g_mlp, _) = t.photometric_loss(w, &pairs);
            (l, positions, d_feat, g_mlp)
        });
    }

    /// A room of eight 24 × 18 views: enough for each frame to have source views, and for
    /// rays of every frame to cross the initial sphere.
    fn eight_view_room() -> Scene {
        room(8, 24, 18)
    }

    /// The depth term's `crossing` variant against finite differences: the patches' rays
    /// cross the initial sphere, their crossings are re-found at every evaluation, and
    /// the loss is the patches' L1 about their median plane distance.
    #[test]
    fn crossing_depth_backward_matches_finite_differences() {
        let scene = eight_view_room();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.depth.enabled = true;
        cfg.depth.variant = crate::depth::Variant::Crossing;
        cfg.depth.weight = 0.7;
        let mut t = Trainer::new(&scene, cfg, None, 5).unwrap();
        let mut rng = Rng::new(17);
        randomise_grid(&mut t, &mut rng);
        // 3 × 3 blocks of pixels whose rays all cross the (randomised) initial sphere.
        let mut patches = CrossingPatches { size: 9, ..Default::default() };
        let mut count = 0;
        let frames = t.sampler.train_frames().to_vec();
        'search: for f in frames {
            for (c0, r0) in (0..16u32).step_by(3).flat_map(|r| (0..22u32).step_by(3).map(move |c| (c, r))) {
                let pixels: Vec<[u32; 2]> = (0..3).flat_map(|r| (0..3).map(move |c| [c0 + c, r0 + r])).collect();
                let rays = t.sampler.rays_at(f, &pixels).unwrap();
                let hits: Option<Vec<f32>> = t.crossings(&rays.origins, &rays.directions).into_iter().collect();
                if let Some(hits) = hits {
                    patches.origins.extend_from_slice(&rays.origins);
                    patches.dirs.extend_from_slice(&rays.directions);
                    patches.t.extend(hits);
                    patches.cos.extend((0..9).map(|i| 0.6 + 0.04 * i as f32));
                    count += 1;
                    if count == 6 {
                        break 'search;
                    }
                }
            }
        }
        println!("{count} patches whose rays all cross");
        assert!(count >= 2);
        let (params, ng) = checked_params(&t);
        let (loss, ..) = t.crossing_depth_loss(&params[ng..], &patches, count);
        assert!(loss > 0.0, "the random grid bends the sphere: {loss}");
        let weight = t.config.depth.weight;
        check_point_term("depth crossings", t, weight, |t, w| t.crossing_depth_loss(w, &patches, count));
    }

    /// `fine_sampler = "prior"`: the fine points are an inverse-CDF sample of the prior's
    /// rendering weights over the coarse sections, so each section receives its share of
    /// them to within one point.
    #[test]
    fn prior_guided_fine_points_follow_the_prior_weights() {
        let scene = room(6, 32, 24);
        let mut pc = prior::config::PriorConfig::preset(prior::config::Preset::Indoor);
        pc.iterations = 150;
        pc.batch_rays = 512;
        pc.density_components = 4;
        pc.appearance_components = 8;
        pc.max_samples_per_ray = 128;
        pc.depth_weight = 2.0;
        let mut pt = prior::train::Trainer::new(&scene, pc, 3).unwrap();
        while pt.step < 150 {
            pt.train_step().unwrap();
        }
        let prior = pt.prior();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.sections = 16;
        cfg.fine_samples = 32;
        cfg.fine_sampler = FineSampler::Prior;
        let t = Trainer::new(&scene, cfg, Some(&prior), 1).unwrap();
        let rays = t.sampler.frame_rays(0).unwrap();
        let n = 60;
        let (o, d) = (&rays.origins[..n * 3], &rays.directions[..n * 3]);
        let jitter = vec![0.37f32; n];
        let (ce, ct) = t.coarse_points(o, d, &jitter);
        let (fe, ft) = t.ray_points(o, d, &jitter);
        let ds = prior.field.config.distance_scale;
        let mut peaked = 0;
        for r in 0..n {
            let coarse = &ct[ce[r] as usize..ce[r + 1] as usize];
            let all = &ft[fe[r] as usize..fe[r + 1] as usize];
            assert_eq!(all.len(), coarse.len() + 32);
            assert!(all.windows(2).all(|w| w[0] <= w[1]), "ray {r}: points sorted");
            let mids: Vec<f32> = coarse
                .windows(2)
                .flat_map(|w| {
                    let tm = 0.5 * (w[0] + w[1]);
                    [0, 1, 2].map(|a| o[3 * r + a] + tm * d[3 * r + a])
                })
                .collect();
            let sigma = prior.density(&mids);
            let (mut trans, mut weights) = (1.0f32, Vec::new());
            for (k, w) in coarse.windows(2).enumerate() {
                let a = 1.0 - (-sigma[k] * ds * (w[1] - w[0])).exp();
                weights.push(trans * a + 1e-5);
                trans *= 1.0 - a;
            }
            let total: f32 = weights.iter().sum();
            for (k, w) in coarse.windows(2).enumerate() {
                let inside = all.iter().filter(|&&x| x > w[0] && x < w[1]).count() as f32;
                let expected = 32.0 * weights[k] / total;
                assert!((inside - expected).abs() <= 1.01, "ray {r} section {k}: {inside} points, expected {expected}");
            }
            peaked += (weights.iter().cloned().fold(0.0, f32::max) > 0.3 * total) as usize;
        }
        println!("{peaked} of {n} rays with a section holding > 30 % of the prior's weight");
        assert!(peaked > n / 4, "the test needs a prior with surfaces: {peaked} of {n} rays peaked");
    }
}
