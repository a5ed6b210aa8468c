//! The prior stage's configuration: one struct, documented fields, presets as TOML files
//! (`presets/indoor.toml`, `presets/object.toml`) compiled into the binary. The resolved
//! configuration is saved next to every checkpoint.

use serde::{Deserialize, Serialize};

/// Added to the density feature before softplus (TensoRF's shift: σ = softplus(f − 10)).
pub const DENSITY_SHIFT: f32 = -10.0;
/// Multiplies step lengths in alpha, α = 1 − exp(−σ·δ·25) (TensoRF's constant; stored with
/// the field, so every consumer of the prior uses the same).
pub const DISTANCE_SCALE: f32 = 25.0;
/// Cells whose alpha at the march step is below this are empty in the occupancy mask.
pub const ALPHA_MASK_THRESHOLD: f32 = 1e-4;
/// Appearance features the basis maps the appearance components to (TensoRF: 27).
pub const APP_FEATURES: usize = 27;
/// A pixel is textured, and its ray carved (`free_space_weight`), where the grey level's
/// standard deviation over its 5 × 5 neighbourhood is at least this.
pub const FREE_SPACE_MIN_TEXTURE: f32 = 0.01;

/// Per ray of `rays`, whether its pixel is textured ([`FREE_SPACE_MIN_TEXTURE`]) in the
/// decoded `images` of its scene: the rays the prior carves, and the complement of the
/// plain rays the surface's Manhattan term acts on.
pub fn textured_rays(images: &[data::image::Image8], rays: &render::RayBatch) -> Vec<bool> {
    (0..rays.len())
        .map(|r| {
            let [col, row] = rays.pixels[r];
            images[rays.frames[r] as usize].texture_std(col, row) >= FREE_SPACE_MIN_TEXTURE
        })
        .collect()
}

/// Every key has a default (the indoor preset's value, [`PriorConfig::default`]), so a
/// configuration file need only hold the keys it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorConfig {
    /// Training iterations (one batch of rays each).
    pub iterations: usize,
    /// Rays per batch.
    pub batch_rays: usize,
    /// Grid voxels at the start (the per-axis resolution follows the box's aspect).
    pub voxels_init: usize,
    /// Grid voxels at the end; the count grows log-linearly at `upsample_at`.
    pub voxels_final: usize,
    /// Fractions of the run at which the grid is upsampled.
    pub upsample_at: Vec<f64>,
    /// Fractions of the run at which the occupancy (alpha) mask is recomputed; the first
    /// also shrinks the box to the occupied region.
    pub mask_update_at: Vec<f64>,
    /// Adam learning rate of the tensors.
    pub lr_grid: f32,
    /// Adam learning rate of the basis and the colour MLP.
    pub lr_mlp: f32,
    /// Both rates decay exponentially to this factor at the end.
    pub lr_final_factor: f32,
    /// L1 weight on the density tensor before the first mask update.
    pub l1_weight_initial: f32,
    /// L1 weight after it.
    pub l1_weight_rest: f32,
    /// Free space ahead of the surfaces the photographs pin: on rays whose pixel is
    /// textured (5 × 5 grey-level standard deviation at least [`FREE_SPACE_MIN_TEXTURE`]),
    /// the opacity gathered before the depth a plane sweep through the neighbouring
    /// photographs finds for the pixel ([`crate::stereo`]; rays without a convincing one are
    /// not carved), less `free_space_margin`, is penalised with this weight (mean over the
    /// batch's rays) from `free_space_from` of the run on; 0 turns it off. The haze in front of a plain wall is
    /// crossed by rays to textured surfaces from other views, so carving it along them
    /// clears it for the plain rays too (space carving by the textured pixels). On in the
    /// indoor preset with the stereo cut (docs/experiments/2026-12-18-free-space-carving.md).
    pub free_space_weight: f32,
    /// Normalised units.
    pub free_space_margin: f32,
    pub free_space_from: f64,
    /// The sweep's least score (mean NCC of the best two source views).
    pub free_space_min_ncc: f32,
    /// Side (normalised units) of the cubes around the points the plane sweep finds on
    /// the training rays, which the free-space term then spares, with their 26 neighbours
    /// ([`crate::terms::Protected`]); 0 carves everywhere. The grid blurs a thin surface
    /// (a table top, a shelf) over a cell or two, and the rays passing close to it on
    /// their way to the floor or a wall behind would carve that blur until the surface is
    /// gone; the sweep finds points on textured surfaces only, so the haze in front of
    /// plain walls is still carved
    /// (docs/experiments/2026-12-25-the-priors-depth-by-part.md).
    pub free_space_protect: f32,
    /// What rays that leave the box unstopped see: `"auto"` (the default: random on an
    /// indoor scene, learned on a scene seen from outside, most cameras outside its box,
    /// and else the colour the images were composited on; alpha images always keep that
    /// colour; see `render::BackgroundModel`),
    /// `"fixed"` (the colour RGBA images were composited on, white unless told black),
    /// `"learned"` (spherical harmonics of the ray direction, `render::environment`) or
    /// `"random"` (a random colour per training ray, so that every ray stops in the box:
    /// from inside a room every ray ends on a surface, and against the fixed white the
    /// plain, light walls of a room are explained by leaving them open;
    /// docs/experiments/2026-12-25-random-background-after-warm-up.md).
    /// Learned, a sky or a far wall behind an object needs no haze in the box to paint it,
    /// and the prior's depth comes out more accurate
    /// (docs/experiments/2026-12-17-learned-background.md).
    pub background: render::BackgroundModel,
    /// Fraction of the run from which the learned background trains; before it, it holds
    /// the fixed colour. Learned from the first step it takes the images' mean colour while
    /// the field is still empty, and a field in front of a background that already matches
    /// the average gets next to no gradient.
    pub background_from: f64,
    /// Fraction of the run from which a random background is drawn; before it, rays see
    /// the fixed colour, against which the textured surfaces form. From the first step, the
    /// noise holds a still-empty field empty on small batches, and what the rays through a
    /// plain wall close first is a sheet in front of it: on the built-in room from 0 the
    /// prior's depth error doubles (1.6 % of the diagonal against 0.73 % with the fixed
    /// colour), from 0.1 it is 0.81 %, from 0.5 0.76 % with the best held-out PSNR of the
    /// four (docs/experiments/2026-12-25-random-background-after-warm-up.md).
    pub random_background_from: f64,
    /// Distance from the camera (normalised units) within which the gradients of each
    /// sample are scaled by (t / d)² (the gradient scaling of "Floaters No More", EGSR
    /// 2023): the volume just in front of a camera is crossed by all of its rays and
    /// otherwise learns fastest, growing the haze seen from the other cameras; 0 turns it off.
    pub near_gradient_distance: f32,
    /// Weight of depth supervision where the dataset has metric depth (RGB-D captures,
    /// the synthetic scenes): L1 between each ray's Σ w t and the measured depth
    /// (normalised units, mean over the rays with a depth); 0 turns it off.
    pub depth_weight: f32,
    /// Ray-march step as a fraction of the voxel size.
    pub step_ratio: f32,
    /// Components of the density and appearance tensors (per plane-line pair).
    pub density_components: usize,
    pub appearance_components: usize,
    /// Hidden width of the colour MLP's two layers (TensoRF: 128). The MLP is most of a
    /// training step's arithmetic (docs/experiments/2026-12-13-prior-on-the-built-in-room.md).
    pub mlp_hidden: usize,
    /// Cap on samples per ray.
    pub max_samples_per_ray: usize,
}

impl Default for PriorConfig {
    /// The indoor preset: rooms seen from inside, sized for a few minutes on 2 CPU cores
    /// (a coarse grid, 32³ → 64³ voxels, and free space carved ahead of the surfaces the
    /// plane sweep finds).
    fn default() -> Self {
        PriorConfig {
            iterations: 400,
            batch_rays: 2048,
            voxels_init: 32 * 32 * 32,
            voxels_final: 64 * 64 * 64,
            upsample_at: vec![0.25, 0.45, 0.65],
            mask_update_at: vec![0.5, 0.75],
            lr_grid: 0.02,
            lr_mlp: 0.001,
            lr_final_factor: 0.1,
            l1_weight_initial: 8e-5,
            l1_weight_rest: 4e-5,
            free_space_weight: 1.0,
            free_space_margin: 0.075,
            free_space_from: default_free_space_from(),
            free_space_min_ncc: 0.8,
            free_space_protect: 0.03,
            background: default_background(),
            background_from: default_background_from(),
            random_background_from: default_random_background_from(),
            near_gradient_distance: 0.0,
            depth_weight: 0.0,
            step_ratio: 0.5,
            density_components: 16,
            appearance_components: 48,
            mlp_hidden: default_mlp_hidden(),
            max_samples_per_ray: 512,
        }
    }
}

fn default_mlp_hidden() -> usize {
    128
}

fn default_free_space_from() -> f64 {
    0.1
}

fn default_background() -> render::BackgroundModel {
    render::BackgroundModel::Auto
}

fn default_background_from() -> f64 {
    0.1
}

fn default_random_background_from() -> f64 {
    0.5
}

/// A named preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    Indoor,
    Object,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown preset '{0}' (expected indoor or object)")]
    UnknownPreset(String),
    #[error("{what}: {msg}")]
    Invalid { what: String, msg: String },
}

impl std::str::FromStr for Preset {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "indoor" => Ok(Preset::Indoor),
            "object" => Ok(Preset::Object),
            _ => Err(ConfigError::UnknownPreset(s.into())),
        }
    }
}

/// Sizes past any capture a CPU trains (a 1024³ grid of 1024 components is tens of GB),
/// refused by [`PriorConfig::validate`] before any memory is taken.
pub const MAX_BATCH_RAYS: usize = 1 << 20;
pub const MAX_VOXELS: usize = 1 << 30;
pub const MAX_COMPONENTS: usize = 1024;

impl PriorConfig {
    /// The preset's configuration: its overlay (`presets/NAME.toml`) on the defaults.
    pub fn preset(p: Preset) -> Self {
        Self::layered(p).config
    }

    /// The preset as the first layers of a configuration, each key remembering its layer.
    pub fn layered(p: Preset) -> stage::Layered<PriorConfig> {
        let mut l = stage::Layered::new(PriorConfig::default());
        if p == Preset::Object {
            l.overlay("preset object", include_str!("../presets/object.toml")).expect("built-in presets parse");
        }
        l
    }

    /// A configuration file (`what` names it in messages) as layers: its `base` preset
    /// (`fallback` when it names none), then its keys. Checked.
    pub fn layered_file(text: &str, what: &str, fallback: Preset) -> Result<stage::Layered<PriorConfig>, ConfigError> {
        let invalid = |msg: String| ConfigError::Invalid { what: what.into(), msg };
        let (base, table) = stage::layers::split_base(text, what).map_err(invalid)?;
        let preset = match base {
            Some(b) => b.parse()?,
            None => fallback,
        };
        let mut l = Self::layered(preset);
        l.overlay_table(&format!("file {what}"), table).map_err(invalid)?;
        l.config.validate().map_err(invalid)?;
        Ok(l)
    }

    /// A configuration from TOML: a whole one (a run's `config.toml`), or the keys that
    /// differ from its `base` preset (the indoor defaults when it names none). Checked.
    pub fn from_toml(text: &str, what: &str) -> Result<Self, ConfigError> {
        Ok(Self::layered_file(text, what, Preset::Indoor)?.config)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the configuration serialises")
    }

    /// Bytes of the grid at its final resolution with its gradients and Adam's two moments
    /// (four `f32` per parameter); a lower bound, since a cube of `voxels_final` cells has
    /// the fewest plane cells. `None` where the count overflows.
    pub fn grid_bytes(&self) -> Option<u64> {
        let r = (self.voxels_final as f64).cbrt().ceil() as u64;
        let components = (self.density_components + self.appearance_components) as u64;
        // Three planes of r² and three lines of r cells per component.
        geom::memory::checked_product(&[3, r, r + 1, components, 16])
    }

    /// Refuses a grid that `budget` cannot hold, saying how much it needs.
    pub fn check_memory(&self, budget: &geom::MemoryBudget) -> Result<(), String> {
        budget.check(
            &format!(
                "the prior's grid (voxels_final = {} with {} + {} components, its gradients and Adam's moments)",
                self.voxels_final, self.density_components, self.appearance_components
            ),
            self.grid_bytes(),
        )
    }

    /// Checks ranges; returns a description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.iterations == 0 || self.batch_rays == 0 {
            return Err("iterations and batch_rays must be at least 1".into());
        }
        for (name, v, most) in [
            ("batch_rays", self.batch_rays, MAX_BATCH_RAYS),
            ("voxels_final", self.voxels_final, MAX_VOXELS),
            ("density_components", self.density_components, MAX_COMPONENTS),
            ("appearance_components", self.appearance_components, MAX_COMPONENTS),
            ("mlp_hidden", self.mlp_hidden, MAX_COMPONENTS),
        ] {
            if v > most {
                return Err(format!("{name} is at most {most} (far beyond what a CPU trains in hours), got {v}"));
            }
        }
        if self.voxels_init < 8 || self.voxels_final < self.voxels_init {
            return Err("voxels_init must be ≥ 8 and voxels_final ≥ voxels_init".into());
        }
        for (key, f) in self
            .upsample_at
            .iter()
            .map(|f| ("upsample_at", f))
            .chain(self.mask_update_at.iter().map(|f| ("mask_update_at", f)))
        {
            if !(0.0..1.0).contains(f) {
                return Err(format!("{key}: schedule fraction {f} is outside [0, 1) (a fraction of the run)"));
            }
        }
        for (name, v) in [
            ("lr_grid", self.lr_grid),
            ("lr_mlp", self.lr_mlp),
            ("lr_final_factor", self.lr_final_factor),
            ("step_ratio", self.step_ratio),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        if self.density_components == 0 || self.appearance_components == 0 {
            return Err(format!(
                "density_components and appearance_components must be at least 1, got {} and {}",
                self.density_components, self.appearance_components
            ));
        }
        if self.mlp_hidden == 0 {
            return Err("mlp_hidden must be at least 1".into());
        }
        if self.max_samples_per_ray == 0 {
            return Err("max_samples_per_ray must be at least 1".into());
        }
        for (name, v) in [
            ("depth_weight", self.depth_weight),
            ("near_gradient_distance", self.near_gradient_distance),
            ("free_space_weight", self.free_space_weight),
            ("free_space_margin", self.free_space_margin),
            ("free_space_protect", self.free_space_protect),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} must be finite and ≥ 0, got {v}"));
            }
        }
        if !(-1.0..=1.0).contains(&self.free_space_min_ncc) {
            return Err(format!("free_space_min_ncc is a correlation (−1–1), got {}", self.free_space_min_ncc));
        }
        if !(0.0..=1.0).contains(&self.free_space_from) {
            return Err(format!("free_space_from is a fraction of the run (0–1), got {}", self.free_space_from));
        }
        for (name, v) in
            [("background_from", self.background_from), ("random_background_from", self.random_background_from)]
        {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} is a fraction of the run (0–1), got {v}"));
            }
        }
        Ok(())
    }

    /// Whether training on `scene` learns the background.
    pub fn learns_background(&self, scene: &data::Scene) -> bool {
        self.background.learned_for(scene)
    }

    /// Whether a run with `other` on `scene` trains the same model as one with `self`:
    /// equal once `background` is resolved for the scene (`"auto"` is `"fixed"` on a
    /// room or on RGBA images, so a run started under one continues under the other).
    pub fn same_run_as(&self, other: &PriorConfig, scene: &data::Scene) -> bool {
        let resolved = |c: &PriorConfig| {
            let mut c = c.clone();
            c.background = match (c.background.random_for(scene), c.learns_background(scene)) {
                (true, _) => render::BackgroundModel::Random,
                (_, true) => render::BackgroundModel::Learned,
                (_, false) => render::BackgroundModel::Fixed,
            };
            c
        };
        resolved(self) == resolved(other)
    }

    /// The step of the run at which a schedule fraction falls.
    pub fn step_at(&self, fraction: f64) -> usize {
        (fraction * self.iterations as f64).round() as usize
    }

    /// Voxel count after `upsamples` upsampling events: log-linear from init to final.
    pub fn voxels_after(&self, upsamples: usize) -> usize {
        let n = self.upsample_at.len();
        if n == 0 {
            return self.voxels_init;
        }
        let t = upsamples.min(n) as f64 / n as f64;
        ((self.voxels_init as f64).ln() * (1.0 - t) + (self.voxels_final as f64).ln() * t).exp().round() as usize
    }
}

/// Per-axis vertex counts for `voxels` voxels over a box of `extent` (cubic voxels, as
/// TensoRF's `N_to_reso`).
pub fn resolution_for(voxels: usize, extent: [f64; 3]) -> [usize; 3] {
    let vol = extent[0] * extent[1] * extent[2];
    let size = (vol / voxels.max(1) as f64).cbrt();
    extent.map(|e| ((e / size).round() as usize).max(2))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes no CPU trains are refused by name before any memory is taken; the presets pass.
    #[test]
    fn a_grid_beyond_the_memory_budget_is_refused_saying_what_it_needs() {
        let budget = geom::MemoryBudget::from_sources(Some("1G"), None).unwrap();
        for preset in [Preset::Indoor, Preset::Object] {
            PriorConfig::preset(preset).check_memory(&budget).unwrap();
        }
        let big = PriorConfig { voxels_final: 1 << 30, ..PriorConfig::preset(Preset::Indoor) };
        big.validate().unwrap();
        let e = big.check_memory(&budget).unwrap_err();
        assert!(
            e.contains("voxels_final = 1073741824") && e.contains("would need") && e.contains("memory budget"),
            "{e}"
        );
    }

    #[test]
    fn absurd_sizes_are_refused() {
        for preset in [Preset::Indoor, Preset::Object] {
            PriorConfig::preset(preset).validate().unwrap();
        }
        let base = PriorConfig::preset(Preset::Indoor);
        let cases: [(&str, fn(&mut PriorConfig)); 3] = [
            ("batch_rays", |c| c.batch_rays = 100_000_000),
            ("voxels_final", |c| c.voxels_final = 1_000_000_000_000),
            ("appearance_components", |c| c.appearance_components = 100_000),
        ];
        for (name, change) in cases {
            let mut c = base.clone();
            change(&mut c);
            let err = c.validate().unwrap_err();
            assert!(err.starts_with(name) && err.contains("at most"), "{err}");
        }
    }

    #[test]
    fn presets_parse_and_round_trip() {
        for p in [Preset::Indoor, Preset::Object] {
            let c = PriorConfig::preset(p);
            assert_eq!(PriorConfig::from_toml(&c.to_toml(), "round trip").unwrap(), c);
        }
        // A partial file is the keys that differ from its base.
        let c = PriorConfig::from_toml("base = \"object\"\niterations = 3", "partial").unwrap();
        assert_eq!(c, PriorConfig { iterations: 3, ..PriorConfig::preset(Preset::Object) });
        assert!(PriorConfig::from_toml("iteration = 3", "typo").is_err());
        assert!(PriorConfig::from_toml("base = \"attic\"", "unknown base").is_err());
    }

    #[test]
    fn schedule() {
        let c = PriorConfig::preset(Preset::Object);
        assert_eq!(c.voxels_after(0), c.voxels_init);
        assert_eq!(c.voxels_after(c.upsample_at.len()), c.voxels_final);
        assert!(c.voxels_after(2) > c.voxels_after(1));
        let r = resolution_for(64 * 64 * 64, [2.0, 1.0, 1.0]);
        assert!((r[0] as f64 / r[1] as f64 - 2.0).abs() < 0.05 && r[0] * r[1] * r[2] > 250_000);
    }
}
