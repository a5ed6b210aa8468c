//! The prior stage's configuration: one struct, documented fields, presets as TOML files
//! (`presets/indoor.toml`, `presets/object.toml`) compiled into the binary. The resolved
//! configuration is saved next to every checkpoint.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// Total-variation weight on the density planes.
    pub tv_weight_density: f32,
    /// Total-variation weight on the appearance planes.
    pub tv_weight_app: f32,
    /// Weight of the distortion loss on the rendering weights (Mip-NeRF 360), mean over
    /// rays, with distances in the normalised frame; 0 turns it off.
    #[serde(default)]
    pub distortion_weight: f32,
    /// Apply the distortion loss only to rays whose pixel is textured: grey-level standard
    /// deviation over its 5 × 5 neighbourhood at least this (0: every ray). On a textured
    /// pixel the photographs pin the surface, so compacting the weights there clears the
    /// haze in front of it; on a plain wall they do not, and the loss alone would compact
    /// the weights onto whatever lies nearest the camera. The loss stays a mean over all
    /// the batch's rays, so its strength follows the share of textured ones.
    #[serde(default)]
    pub distortion_min_texture: f32,
    /// Free space ahead of the surfaces the photographs pin: on rays whose pixel is
    /// textured (5 × 5 grey-level standard deviation at least `free_space_min_texture`),
    /// the opacity gathered before the ray's surface (`free_space_cut`), less
    /// `free_space_margin`, is penalised with this weight (mean over the batch's rays) from
    /// `free_space_from` of the run on; 0 turns it off. The haze in front of a plain wall is
    /// crossed by rays to textured surfaces from other views, so carving it along them
    /// clears it for the plain rays too (space carving by the textured pixels). On in the
    /// indoor preset with the stereo cut (BENCHMARKS.md, "Free space up to the stereo depth").
    #[serde(default)]
    pub free_space_weight: f32,
    #[serde(default = "default_free_space_min_texture")]
    pub free_space_min_texture: f32,
    /// Normalised units.
    #[serde(default = "default_free_space_margin")]
    pub free_space_margin: f32,
    #[serde(default = "default_free_space_from")]
    pub free_space_from: f64,
    /// Carve only along rays whose largest rendering weight reaches this (0: every
    /// textured ray): a ray whose weights are still spread has no settled surface to carve
    /// ahead of.
    #[serde(default)]
    pub free_space_min_peak: f32,
    /// Where a ray's carving stops: `"stereo"` (the default: `free_space_margin` before
    /// the depth a plane sweep through the neighbouring photographs finds for its pixel,
    /// `prior::stereo`; rays without a convincing one are not carved) or `"peak"` (that
    /// margin before the ray's largest rendering weight; it settles every ambiguity at the
    /// box's far faces and collapses 7scenes-50 and the fox, BENCHMARKS.md).
    #[serde(default)]
    pub free_space_cut: FreeSpaceCut,
    /// The sweep's least score (mean NCC of the best two source views) for `"stereo"`.
    #[serde(default = "default_free_space_min_ncc")]
    pub free_space_min_ncc: f32,
    /// Where the plane sweep answers (`free_space_cut = "stereo"`, from `free_space_from`
    /// on), also pull the ray's rendered depth Σ w t towards the sweep's depth, once it is
    /// more than `free_space_margin` away: L1 beyond that band with this weight, mean over
    /// the batch's rays (as the carving); 0 turns it off. Only where the dataset has no
    /// metric depth of its own. The carving alone empties the space before a surface the
    /// photographs pin but does not put the surface there: furniture few views see stays
    /// painted on the wall behind it. Off in the presets: on the built-in room (2.5) the objects' F
    /// rises from 0.33 to 0.49 but the whole room's falls from 0.66 to 0.56, and on
    /// 7scenes-50, whose sweep answers lie mostly in front of the surface, the depth error
    /// doubles; the fox gains 0.65 dB (BENCHMARKS.md, "The stereo depth as a target").
    #[serde(default)]
    pub stereo_depth_weight: f32,
    /// Train against a random background colour per ray (then no background is learned).
    #[serde(default)]
    pub random_background: bool,
    /// What rays that leave the box unstopped see: `"auto"` (the default: learned for a
    /// scene seen from outside whose images have no alpha channel, else the colour they
    /// were composited on; never for indoor scenes, see `render::BackgroundModel`),
    /// `"fixed"` (the colour RGBA images were composited on, white unless told black) or
    /// `"learned"` (spherical harmonics of the ray direction, `render::environment`).
    /// Learned, a sky or a far wall behind an object needs no haze in the box to paint it:
    /// on the cow in the object scene the prior's depth error fell from 6.6 to 1.1 cm.
    #[serde(default = "default_background")]
    pub background: render::BackgroundModel,
    /// Degree of the learned background's spherical harmonics (0: one colour; at most 3).
    #[serde(default = "default_background_degree")]
    pub background_degree: usize,
    /// Fraction of the run from which the learned background trains; before it, it holds
    /// the fixed colour. Learned from the first step it takes the images' mean colour while
    /// the field is still empty, and a field in front of a background that already matches
    /// the average gets next to no gradient.
    #[serde(default = "default_background_from")]
    pub background_from: f64,
    /// Distance from the camera (normalised units) within which the gradients of each
    /// sample are scaled by (t / d)² (the gradient scaling of "Floaters No More", EGSR
    /// 2023): the volume just in front of a camera is crossed by all of its rays and
    /// otherwise learns fastest, growing the haze seen from the other cameras; 0 turns it off.
    #[serde(default)]
    pub near_gradient_distance: f32,
    /// Weight of depth supervision where the dataset has metric depth (RGB-D captures,
    /// the synthetic scenes): L1 between each ray's Σ w t and the measured depth
    /// (normalised units, mean over the rays with a depth); 0 turns it off.
    #[serde(default)]
    pub depth_weight: f32,
    /// Ray-march step as a fraction of the voxel size.
    pub step_ratio: f32,
    /// Cells whose alpha (at the march step) is below this are empty in the mask.
    pub alpha_mask_threshold: f32,
    /// Added to the density feature before softplus.
    pub density_shift: f32,
    /// Multiplies step lengths in alpha (kept the same by every consumer of the prior).
    pub distance_scale: f32,
    pub density_components: usize,
    pub appearance_components: usize,
    pub app_features: usize,
    /// Hidden width of the colour MLP's two layers (TensoRF: 128). The MLP is most of a
    /// training step's arithmetic (BENCHMARKS.md, "Where the prior's time goes").
    #[serde(default = "default_mlp_hidden")]
    pub mlp_hidden: usize,
    /// Cap on samples per ray.
    pub max_samples_per_ray: usize,
}

fn default_mlp_hidden() -> usize {
    128
}

fn default_free_space_min_texture() -> f32 {
    0.01
}

fn default_free_space_margin() -> f32 {
    0.05
}

fn default_free_space_min_ncc() -> f32 {
    0.7
}

/// Where the free-space term's carving stops along a ray (`PriorConfig::free_space_cut`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FreeSpaceCut {
    Peak,
    #[default]
    Stereo,
}

fn default_free_space_from() -> f64 {
    0.1
}

fn default_background() -> render::BackgroundModel {
    render::BackgroundModel::Auto
}

fn default_background_degree() -> usize {
    render::environment::DEFAULT_DEGREE
}

fn default_background_from() -> f64 {
    0.1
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

impl PriorConfig {
    /// The preset's configuration.
    pub fn preset(p: Preset) -> Self {
        let text = match p {
            Preset::Indoor => include_str!("../presets/indoor.toml"),
            Preset::Object => include_str!("../presets/object.toml"),
        };
        Self::from_toml(text, "built-in preset").expect("built-in presets parse")
    }

    /// Parses a TOML configuration (every field required), then checks it.
    pub fn from_toml(text: &str, what: &str) -> Result<Self, ConfigError> {
        let c: PriorConfig =
            toml::from_str(text).map_err(|e| ConfigError::Invalid { what: what.into(), msg: e.to_string() })?;
        c.validate().map_err(|msg| ConfigError::Invalid { what: what.into(), msg })?;
        Ok(c)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the configuration serialises")
    }

    /// Checks ranges; returns a description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.iterations == 0 || self.batch_rays == 0 {
            return Err("iterations and batch_rays must be at least 1".into());
        }
        if self.voxels_init < 8 || self.voxels_final < self.voxels_init {
            return Err("voxels_init must be ≥ 8 and voxels_final ≥ voxels_init".into());
        }
        for f in self.upsample_at.iter().chain(&self.mask_update_at) {
            if !(0.0..1.0).contains(f) {
                return Err(format!("schedule fraction {f} is outside [0, 1)"));
            }
        }
        for (name, v) in [
            ("lr_grid", self.lr_grid),
            ("lr_mlp", self.lr_mlp),
            ("lr_final_factor", self.lr_final_factor),
            ("step_ratio", self.step_ratio),
            ("distance_scale", self.distance_scale),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        if self.density_components == 0 || self.appearance_components == 0 || self.app_features == 0 {
            return Err("component counts must be at least 1".into());
        }
        if self.mlp_hidden == 0 {
            return Err("mlp_hidden must be at least 1".into());
        }
        if self.max_samples_per_ray == 0 {
            return Err("max_samples_per_ray must be at least 1".into());
        }
        for (name, v) in [
            ("distortion_weight", self.distortion_weight),
            ("distortion_min_texture", self.distortion_min_texture),
            ("depth_weight", self.depth_weight),
            ("near_gradient_distance", self.near_gradient_distance),
            ("free_space_weight", self.free_space_weight),
            ("free_space_min_texture", self.free_space_min_texture),
            ("free_space_margin", self.free_space_margin),
            ("free_space_min_peak", self.free_space_min_peak),
            ("stereo_depth_weight", self.stereo_depth_weight),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} must be finite and ≥ 0, got {v}"));
            }
        }
        if self.background_degree > render::environment::MAX_DEGREE {
            return Err(format!(
                "background_degree is at most {}, got {}",
                render::environment::MAX_DEGREE,
                self.background_degree
            ));
        }
        if !(-1.0..=1.0).contains(&self.free_space_min_ncc) {
            return Err(format!("free_space_min_ncc is a correlation (−1–1), got {}", self.free_space_min_ncc));
        }
        if self.stereo_depth_weight > 0.0
            && !(self.free_space_weight > 0.0 && self.free_space_cut == FreeSpaceCut::Stereo)
        {
            return Err(
                "stereo_depth_weight needs the plane sweep: free_space_weight > 0 and free_space_cut = \"stereo\""
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.free_space_from) {
            return Err(format!("free_space_from is a fraction of the run (0–1), got {}", self.free_space_from));
        }
        if !(0.0..=1.0).contains(&self.background_from) {
            return Err(format!("background_from is a fraction of the run (0–1), got {}", self.background_from));
        }
        if self.random_background && self.background == render::BackgroundModel::Learned {
            return Err("random_background and background = \"learned\" exclude each other".into());
        }
        Ok(())
    }

    /// Whether training on `scene` learns the background.
    pub fn learns_background(&self, scene: &data::Scene) -> bool {
        !self.random_background && self.background.learned_for(scene)
    }

    /// Whether a run with `other` on `scene` trains the same model as one with `self`:
    /// equal once `background` is resolved for the scene (`"auto"` is `"fixed"` on a
    /// room or on RGBA images, so a run started under one continues under the other).
    pub fn same_run_as(&self, other: &PriorConfig, scene: &data::Scene) -> bool {
        let resolved = |c: &PriorConfig| {
            let mut c = c.clone();
            c.background = match c.learns_background(scene) {
                true => render::BackgroundModel::Learned,
                false => render::BackgroundModel::Fixed,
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

    #[test]
    fn presets_parse_and_round_trip() {
        for p in [Preset::Indoor, Preset::Object] {
            let c = PriorConfig::preset(p);
            assert_eq!(PriorConfig::from_toml(&c.to_toml(), "round trip").unwrap(), c);
        }
        assert!(PriorConfig::from_toml("iterations = 3", "partial").is_err());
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
