//! The surface stage's configuration; presets as TOML (`presets/*.toml`) compiled in.

use serde::{Deserialize, Serialize};

/// Every key has a default (the indoor preset's value, [`SurfaceConfig::default`]), so a
/// configuration file need only hold the keys it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceConfig {
    /// The SDF network: "grid" (hash grid + small MLP, the default) or "neus-mlp" (the
    /// paper's 8×256 MLP).
    pub field: crate::field::FieldKind,
    /// Hash-grid rows per level as a power of two (the `grid` field's size: 2^16 rows of
    /// 2 features per level keep one level's table in a 1 MiB L2 cache; larger tables hold
    /// finer detail in big scenes at a slower step).
    pub grid_log2_size: u32,
    /// Training steps.
    pub iterations: usize,
    /// Rays per step.
    pub batch_rays: usize,
    /// Stratified sections per ray (the SDF is evaluated at sections + 1 points).
    pub sections: usize,
    /// Points added per ray by hierarchical up-sampling (0: none).
    pub fine_samples: usize,
    /// What places the fine points: the SDF's rendering weights at a fixed s ("sdf", NeuS)
    /// or the prior's ("prior"; without a prior, the SDF's).
    pub fine_sampler: FineSampler,
    /// Adam learning rates of the hash grid and of the MLPs.
    pub lr_grid: f32,
    pub lr_mlp: f32,
    /// Learning rate of ln s.
    pub lr_s: f32,
    /// Warm-up as a fraction of the run, then cosine decay to `lr_min_factor` of the rates.
    pub warmup: f64,
    pub lr_min_factor: f32,
    /// Hash-grid levels active at the start; all are active from `coarse_to_fine_until`
    /// (a fraction of the run).
    pub initial_levels: usize,
    pub coarse_to_fine_until: f64,
    /// λ1 of L_σ (prior density) and λ2 of L_c (prior colour) at the start; both decay
    /// exponentially to `prior_final_factor` of their start value at the end.
    pub lambda_sigma: f32,
    pub lambda_color: f32,
    pub prior_final_factor: f32,
    /// λ3 of the eikonal term.
    pub lambda_eikonal: f32,
    /// Weight of the curvature term (0: off): mean |Δf| of the SDF's Laplacian by central
    /// differences at the eikonal step (Neuralangelo, CVPR 2023), at one point per opaque
    /// ray drawn from its rendering weights, i.e. on the surface. It penalises bends the
    /// photometry does not ask for, which on plain walls is all of them. On the surface
    /// only: a room's distance field bends sharply on its medial axis, far from any wall,
    /// and penalising that resists the walls moving out to the corners
    /// (docs/experiments/2026-12-14-curvature.md).
    pub lambda_curvature: f32,
    /// The curvature weight falls linearly to 0 at this fraction of the run (0: constant),
    /// as the finer grid levels that carry edges come in.
    pub curvature_until: f64,
    /// Weight of the Manhattan term (0: off): at one point on the surface per opaque ray
    /// whose pixel is plain, the SDF's normal is pulled onto the axis of the room's frame
    /// (read from the prior) it lies within 25° of ([`crate::losses::manhattan`]). It
    /// flattens plain walls the prior leaves mottled
    /// (docs/experiments/2026-12-25-manhattan-plain-surfaces.md).
    pub lambda_manhattan: f32,
    /// L_σ supervises a sample where the prior's alpha at its own march step is above
    /// `sigma_occupied_alpha` (weight 1) or below `sigma_empty_alpha` (weight 0.5).
    pub sigma_occupied_alpha: f32,
    pub sigma_empty_alpha: f32,
    /// Initial sphere: radius (normalised units) and whether it is inverted (rooms).
    pub init_radius: f32,
    pub inverted: bool,
    /// Marching-cubes resolution of the final mesh (points along the longest side).
    pub mesh_resolution: usize,
    /// Floor of the inverse deviation s, growing log-linearly from the initial s to this
    /// value over the run (0: no floor, s is only learned).
    pub s_floor_final: f32,
    /// Weight of the free-space hinge at the training cameras (0: off): the SDF at each
    /// camera centre is held above [`CAMERA_FREE_SPACE_MARGIN`].
    pub camera_free_space: f32,
    /// What rays that leave the box unstopped see: `"fixed"` (the default: the colour RGBA
    /// images were composited on), `"auto"` (learned for a scene seen from
    /// outside whose images have no alpha channel, else the colour they were composited
    /// on) or
    /// `"learned"` (spherical harmonics of the ray direction, `render::environment`,
    /// started from the prior's when it learned one). Off by default: a surface learning it
    /// on an object scene loses the ground and the object
    /// (docs/experiments/2026-12-17-learned-background.md).
    pub background: render::BackgroundModel,
    /// Degree of the learned background's spherical harmonics (0: one colour; at most 3).
    pub background_degree: usize,
    /// Multi-view consistency (paper §3.2): rays from source views towards each reference
    /// ray's surface crossing join the batch when the visibility check passes.
    pub multiview: MultiviewConfig,
    /// Depth consistency (paper §3.3).
    pub depth: crate::depth::DepthConfig,
    pub sensor_depth: SensorDepthConfig,
    /// `+mono`: monocular depth and normal cues.
    pub mono: crate::mono::MonoConfig,
    /// Points the plane sweep through the photographs finds, held on the zero level
    /// (off by default; `sweep`).
    pub sweep_points: crate::sweep::SweepPointsConfig,
}

impl Default for SurfaceConfig {
    /// The indoor preset: rooms seen from inside (an inverted-sphere start, free space at
    /// the cameras), sized for minutes on a laptop CPU; schedules are fractions of the run.
    fn default() -> Self {
        SurfaceConfig {
            field: crate::field::FieldKind::Grid,
            grid_log2_size: engine::encodings::hash_grid::HashGridConfig::default().log2_table_size,
            iterations: 2000,
            batch_rays: 1024,
            sections: 64,
            fine_samples: 0,
            fine_sampler: FineSampler::Sdf,
            lr_grid: 0.01,
            lr_mlp: 0.001,
            lr_s: 0.005,
            warmup: 0.02,
            lr_min_factor: 0.05,
            initial_levels: 4,
            coarse_to_fine_until: 0.5,
            lambda_sigma: 0.3,
            lambda_color: 0.1,
            prior_final_factor: 0.1,
            lambda_eikonal: 0.2,
            lambda_curvature: 1e-3,
            curvature_until: 0.5,
            lambda_manhattan: 0.1,
            sigma_occupied_alpha: 0.5,
            sigma_empty_alpha: 0.01,
            init_radius: 0.9,
            inverted: true,
            mesh_resolution: 256,
            s_floor_final: 800.0,
            camera_free_space: 0.1,
            background: render::BackgroundModel::Fixed,
            background_degree: default_background_degree(),
            multiview: MultiviewConfig::default(),
            depth: crate::depth::DepthConfig::default(),
            sensor_depth: SensorDepthConfig::default(),
            mono: crate::mono::MonoConfig::default(),
            sweep_points: crate::sweep::SweepPointsConfig::default(),
        }
    }
}

/// What places the hierarchical (fine) points along each ray.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FineSampler {
    #[default]
    Sdf,
    Prior,
}

/// `+depth` (the paper's Table 1): metric depth supervision from the dataset's own depth
/// maps (RGB-D sensors, the synthetic scenes' depth). L1 between each training ray's
/// rendered depth Σ wᵢ tᵢ (normalised units along the ray, not divided by the opacity, so
/// it also asks for an opaque surface there) and the measured depth, over the rays whose
/// pixel has a valid metric depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorDepthConfig {
    pub enabled: bool,
    /// Loss weight (0.5: on a real RGB-D capture a weight of 0.1 left the mesh much further
    /// from a TSDF fusion of the sensor depth;
    /// docs/experiments/2026-12-13-7scenes-and-sensor-depth.md).
    pub weight: f32,
    /// Fraction of the run from which it applies.
    pub from: f64,
}

impl Default for SensorDepthConfig {
    fn default() -> Self {
        SensorDepthConfig { enabled: false, weight: 0.5, from: 0.0 }
    }
}

fn default_background_degree() -> usize {
    render::environment::DEFAULT_DEGREE
}

/// The free-space hinge's margin at the cameras (normalised units).
pub const CAMERA_FREE_SPACE_MARGIN: f32 = 0.05;

/// How a point's visibility from a source view is decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VisibilityMethod {
    /// The paper's check (Eq. 5–6): the prior rendered in [d* − Δ, d* + Δ] along the
    /// source ray against the source pixel.
    Prior,
    /// The same rendering divided by its opacity (robust to a prior whose density is
    /// spread over more than 2Δ).
    PriorNormalized,
    /// The reference pixel's colour against the source pixel's (as MVS does); also what
    /// runs without a prior.
    Projection,
    /// The prior's geometry instead of its colour: visible when the prior's transmittance
    /// from the source camera to Δ before p* is at least ½ (the prior holds nothing in
    /// between). With a prior whose density sits on the surfaces it is the most accurate
    /// of these checks (docs/experiments/2026-12-13-visibility-checks.md); a hazy prior
    /// blocks every ray.
    PriorTransmittance,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiviewConfig {
    pub enabled: bool,
    /// Fraction of the run from which it applies (paper: 0.5).
    pub from: f64,
    /// Reference rays per step whose crossing is looked for (the first ones of the batch).
    pub rays: usize,
    /// Source views per reference view (K).
    pub k: usize,
    pub visibility: VisibilityMethod,
    /// Half-length Δ (normalised units) of the local rendering (its samples are the
    /// paper's M = [`crate::multiview::SAMPLES`]), threshold t0 on the mean absolute RGB
    /// difference.
    pub delta: f32,
    pub t0: f32,
}

impl Default for MultiviewConfig {
    fn default() -> Self {
        MultiviewConfig {
            enabled: false,
            from: 0.5,
            rays: 128,
            k: 3,
            visibility: VisibilityMethod::Prior,
            delta: 0.1,
            t0: 0.02,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    Indoor,
    Object,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "indoor" => Ok(Preset::Indoor),
            "object" => Ok(Preset::Object),
            _ => Err(format!("unknown surface preset '{s}' (expected indoor or object)")),
        }
    }
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Indoor => "indoor",
            Preset::Object => "object",
        }
    }
}

/// The finest mesh the surface stage extracts at the end of training: the output of a
/// finer one may not fit in memory, which `nerfprior mesh` checks against the budget.
pub const MAX_MESH_RESOLUTION: usize = 2048;

impl SurfaceConfig {
    /// The preset's configuration: its overlay (`presets/NAME.toml`) on the defaults.
    pub fn preset(p: Preset) -> Self {
        Self::layered(p).config
    }

    /// The preset as the first layers of a configuration, each key remembering its layer.
    pub fn layered(p: Preset) -> stage::Layered<SurfaceConfig> {
        let mut l = stage::Layered::new(SurfaceConfig::default());
        if p == Preset::Object {
            l.overlay("preset object", include_str!("../presets/object.toml")).expect("built-in presets parse");
        }
        l
    }

    /// A configuration file (`what` names it in messages) as layers: its `base` preset
    /// (`fallback` when it names none), then its keys. Checked.
    pub fn layered_file(text: &str, what: &str, fallback: Preset) -> Result<stage::Layered<SurfaceConfig>, String> {
        let (base, table) = stage::layers::split_base(text, what)?;
        let preset = match base {
            Some(b) => b.parse().map_err(|e| format!("{what}: {e}"))?,
            None => fallback,
        };
        let mut l = Self::layered(preset);
        l.overlay_table(&format!("file {what}"), table)?;
        l.config.validate().map_err(|e| format!("{what}: {e}"))?;
        Ok(l)
    }

    /// A configuration from TOML: a whole one (a run's `config.toml`), or the keys that
    /// differ from its `base` preset (the indoor defaults when it names none). Checked.
    pub fn from_toml(text: &str, what: &str) -> Result<Self, String> {
        Ok(Self::layered_file(text, what, Preset::Indoor)?.config)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the configuration serialises")
    }

    /// Bytes of the hash grid with its gradients and Adam's two moments (four `f32` per
    /// parameter), every level at its full table: an upper bound (coarse levels hold fewer
    /// rows). `None` where the count overflows.
    pub fn grid_bytes(&self) -> Option<u64> {
        let g = engine::encodings::hash_grid::HashGridConfig::default();
        geom::memory::checked_product(&[g.levels as u64, 1u64.checked_shl(self.grid_log2_size)?, g.features as u64, 16])
    }

    /// Refuses a hash grid that `budget` cannot hold, saying how much it needs.
    pub fn check_memory(&self, budget: &geom::MemoryBudget) -> Result<(), String> {
        budget.check(
            &format!(
                "the surface's hash grid (grid_log2_size = {}, its gradients and Adam's moments)",
                self.grid_log2_size
            ),
            self.grid_bytes(),
        )
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.background == render::BackgroundModel::Random {
            return Err(
                "background = \"random\" is the prior's only (the surface keeps \"fixed\", \"auto\" or \"learned\")"
                    .into(),
            );
        }
        if self.background_degree > render::environment::MAX_DEGREE {
            return Err(format!(
                "background_degree is at most {}, got {}",
                render::environment::MAX_DEGREE,
                self.background_degree
            ));
        }
        if self.iterations == 0 || self.batch_rays == 0 || self.sections < 2 {
            return Err("iterations and batch_rays must be ≥ 1 and sections ≥ 2".into());
        }
        if self.batch_rays > prior::config::MAX_BATCH_RAYS {
            return Err(format!("batch_rays is at most {}, got {}", prior::config::MAX_BATCH_RAYS, self.batch_rays));
        }
        let other = [
            ("lr_grid", self.lr_grid),
            ("lr_mlp", self.lr_mlp),
            ("lr_s", self.lr_s),
            ("lambda_sigma", self.lambda_sigma),
            ("lambda_color", self.lambda_color),
            ("lambda_eikonal", self.lambda_eikonal),
            ("lambda_curvature", self.lambda_curvature),
            ("lambda_manhattan", self.lambda_manhattan),
            ("lr_min_factor", self.lr_min_factor),
            ("prior_final_factor", self.prior_final_factor),
            ("sigma_occupied_alpha", self.sigma_occupied_alpha),
            ("sigma_empty_alpha", self.sigma_empty_alpha),
            ("init_radius", self.init_radius),
            ("s_floor_final", self.s_floor_final),
            ("camera_free_space", self.camera_free_space),
        ];
        if let Some((name, v)) = other.iter().find(|(_, v)| !v.is_finite() || *v < 0.0) {
            return Err(format!("{name} must be finite and ≥ 0, got {v}"));
        }
        if !(0.0..=1.0).contains(&self.warmup)
            || !(0.0..=1.0).contains(&self.coarse_to_fine_until)
            || !(0.0..=1.0).contains(&self.curvature_until)
        {
            return Err("warmup, coarse_to_fine_until and curvature_until are fractions of the run (0–1)".into());
        }
        let mv = &self.multiview;
        if !(0.0..=1.0).contains(&mv.from) || !(mv.delta > 0.0) || !(mv.t0 > 0.0) {
            return Err("multiview: from is a fraction of the run (0–1); delta and t0 must be > 0".into());
        }
        if mv.enabled && (mv.k == 0 || mv.rays == 0) {
            return Err(format!(
                "multiview: k (source views per reference view) and rays must be ≥ 1 when it is enabled, got k = {}, rays = {}",
                mv.k, mv.rays
            ));
        }
        let dc = &self.depth;
        if !(0.0..=1.0).contains(&dc.from) || dc.size < 2 || dc.stride == 0 || dc.patches == 0 || !(dc.weight >= 0.0) {
            return Err(
                "depth: from is a fraction of the run (0–1); size ≥ 2, stride ≥ 1, patches ≥ 1, weight ≥ 0".into()
            );
        }
        let sd = &self.sensor_depth;
        if !((0.0..=1.0).contains(&sd.from) && sd.weight.is_finite() && sd.weight >= 0.0) {
            return Err("sensor_depth: from is a fraction of the run (0–1) and weight must be finite and ≥ 0".into());
        }
        self.mono.validate()?;
        self.sweep_points.validate()?;
        if !(10..=24).contains(&self.grid_log2_size) {
            return Err(format!(
                "grid_log2_size is a power of two of the hash table's rows per level, 10–24 (2^24 rows of 2 features \
                 are 128 MiB a level), got {}",
                self.grid_log2_size
            ));
        }
        if !(8..=MAX_MESH_RESOLUTION).contains(&self.mesh_resolution) {
            return Err(format!(
                "mesh_resolution is 8 to {MAX_MESH_RESOLUTION} grid points along the box's longest side \
                 (`nerfprior mesh RUN --res N` extracts finer meshes after training), got {}",
                self.mesh_resolution
            ));
        }
        Ok(())
    }

    /// Starts from inside the scene, as the indoor preset does: the inverted sphere grown to
    /// hold the cameras (up to the box's corners, radius √3: cameras farther out, as around
    /// an object, stay outside it, where the SDF is positive anyway), and the free-space term
    /// at each camera. For scenes that fill every
    /// view although the cameras look at them from outside (an object standing on a ground,
    /// a capture with a wall behind it): a sphere start there has no background to stand
    /// for and the surface becomes a sheet
    /// (docs/experiments/2026-12-16-bunny-in-the-object-scene.md).
    pub fn start_inside_scene(&mut self) {
        let indoor = SurfaceConfig::preset(Preset::Indoor);
        self.inverted = indoor.inverted;
        self.init_radius = indoor.init_radius;
        self.camera_free_space = indoor.camera_free_space;
    }

    /// Trusts the prior's geometry: L_σ held strongly for the whole run (λ1 = 3; no decay of
    /// λ1 nor of λ2, the prior colour's weight), 32 fine points per ray drawn from the
    /// prior's rendering weights, no curvature term (`lambda_curvature` and `curvature_until`
    /// 0).
    /// For a prior whose rays stop sharply (a textured scene, or one trained with depth); on a
    /// hazy prior the strong weight follows the haze
    /// (docs/experiments/2026-12-14-what-the-surface-takes-from-the-prior.md).
    /// `configs/surface-trusted-prior.toml` is the indoor preset with this applied.
    pub fn trust_prior(&mut self) {
        self.lambda_sigma = 3.0;
        self.prior_final_factor = 1.0;
        self.fine_samples = 32;
        self.fine_sampler = FineSampler::Prior;
        self.lambda_curvature = 0.0;
        self.curvature_until = 0.0;
    }

    /// L_σ's occupied samples only where the prior is opaque over its own step
    /// (`sigma_occupied_alpha` 0.98 instead of 0.5), for a trusted prior of a closed scene:
    /// there the band of alpha 0.5–0.98 is the soft front of the walls, which otherwise
    /// becomes lumps, blobs and an inward offset of the surface. In a capture whose
    /// background shows (the fox) that band carries the geometry, so only closed scenes get
    /// it (docs/experiments/2026-12-18-occupied-threshold.md).
    pub fn occupied_core_only(&mut self) {
        self.sigma_occupied_alpha = 0.98;
    }

    /// The plane sweep's points held on the zero level (`sweep_points.weight` 1), for a
    /// trusted prior of a closed scene: where the prior paints the furniture onto the walls
    /// behind it, the sweep still finds the furniture's textured edges (docs/experiments,
    /// "sweep points").
    pub fn hold_sweep_points(&mut self) {
        self.sweep_points.weight = 1.0;
    }

    /// λ(progress) of the prior terms: exponential decay from λ to λ·final_factor.
    pub fn prior_weight(&self, lambda: f32, progress: f64) -> f32 {
        lambda * self.prior_final_factor.max(1e-12).powf(progress.clamp(0.0, 1.0) as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hash_grid_beyond_the_memory_budget_is_refused_saying_what_it_needs() {
        let budget = geom::MemoryBudget::from_sources(Some("1G"), None).unwrap();
        let ok = SurfaceConfig::preset(Preset::Indoor);
        ok.check_memory(&budget).unwrap();
        let big = SurfaceConfig { grid_log2_size: 24, ..ok };
        big.validate().unwrap();
        let e = big.check_memory(&budget).unwrap_err();
        assert!(e.contains("grid_log2_size = 24") && e.contains("would need"), "{e}");
    }

    #[test]
    fn values_no_run_can_use_are_refused_by_name() {
        let ok = SurfaceConfig::preset(Preset::Indoor);
        assert!(ok.validate().is_ok());
        let cases: [(&str, fn(&mut SurfaceConfig)); 7] = [
            ("mesh_resolution", |c| c.mesh_resolution = 100_000),
            ("mesh_resolution", |c| c.mesh_resolution = 0),
            ("batch_rays", |c| c.batch_rays = 100_000_000),
            ("lr_grid", |c| c.lr_grid = -1.0),
            ("lambda_eikonal", |c| c.lambda_eikonal = f32::NAN),
            ("grid_log2_size", |c| c.grid_log2_size = 64),
            ("multiview", |c| {
                c.multiview.enabled = true;
                c.multiview.k = 0;
            }),
        ];
        for (name, change) in cases {
            let mut c = ok.clone();
            change(&mut c);
            let e = c.validate().unwrap_err();
            assert!(e.contains(name), "{name}: {e}");
        }
    }
}
