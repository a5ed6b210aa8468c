//! One module per command group, each with its clap arguments and a `run` that maps them
//! onto the library. Here: the arguments several commands share, the fixed sets some
//! flags choose from, and the readers of run folders and configuration files.

pub mod ablate;
pub mod bench;
pub mod demo;
pub mod eval;
pub mod inspect;
pub mod mesh;
pub mod prepare;
pub mod prior;
pub mod reconstruct;
pub mod report;
pub mod surface;
pub mod survey;
pub mod synth;
pub mod tsdf;
pub mod view;
pub mod visibility;

use anyhow::{Context, Result};
use clap::ValueEnum;
use std::path::{Path, PathBuf};

/// A count of at least one (iterations, rays, views).
pub fn at_least_one(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(_) => Err("must be at least 1".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite number above zero (a length, a rate).
pub fn positive(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        Ok(x) => Err(format!("{x} is not a finite number above 0")),
        Err(e) => Err(e.to_string()),
    }
}

/// The dataset a training stage reads, the scale of its images and the stage's seed
/// (`prior`, `surface`, `reconstruct`).
#[derive(clap::Args)]
pub struct StageData {
    /// The dataset (any supported format).
    pub data: PathBuf,
    /// Integer image downscale factor.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub downscale: u32,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The length and resumption of a single stage's training (`prior`, `surface`).
#[derive(clap::Args)]
pub struct Training {
    /// Training iterations [default: the preset's].
    #[arg(long, value_parser = at_least_one)]
    pub iters: Option<usize>,
    /// Rays per batch [default: the preset's].
    #[arg(long, value_parser = at_least_one)]
    pub batch: Option<usize>,
    /// Continue from the checkpoint in the output folder.
    #[arg(long)]
    pub resume: bool,
}

/// `--preset` (`prior`, `surface`, `ablate`, `reconstruct`).
#[derive(clap::Args)]
pub struct PresetArg {
    /// indoor or object [default: from where the cameras are].
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
}

impl PresetArg {
    /// The preset given, else the one for the kind of the scene.
    pub fn or_scene(&self, scene: &data::Scene) -> Preset {
        self.preset.unwrap_or(Preset::of(scene.kind))
    }

    /// The preset given, else the one for where the cameras of the dataset at `path` are
    /// (read without decoding its images).
    pub fn or_load(&self, path: &Path, downscale: u32) -> Result<Preset> {
        Ok(match self.preset {
            Some(p) => p,
            None => {
                let opts = data::LoadOptions { decode: false, downscale, ..Default::default() };
                Preset::of(data::load(path, &opts)?.kind)
            }
        })
    }
}

/// The stage presets.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    Indoor,
    Object,
}

impl Preset {
    /// The preset for a kind of scene.
    pub fn of(kind: data::SceneKind) -> Self {
        if kind == data::SceneKind::Indoor {
            Preset::Indoor
        } else {
            Preset::Object
        }
    }

    /// The prior's preset of that name.
    pub fn prior(self) -> ::prior::config::Preset {
        match self {
            Preset::Indoor => ::prior::config::Preset::Indoor,
            Preset::Object => ::prior::config::Preset::Object,
        }
    }

    /// The surface's preset of that name.
    pub fn surface(self) -> ::surface::Preset {
        match self {
            Preset::Indoor => ::surface::Preset::Indoor,
            Preset::Object => ::surface::Preset::Object,
        }
    }
}

/// `--quality` (`demo`, `reconstruct`): [`pipeline::Quality`] by name.
#[derive(Clone, Copy, ValueEnum)]
pub enum Quality {
    Fast,
    Balanced,
    Best,
}

impl From<Quality> for pipeline::Quality {
    fn from(q: Quality) -> Self {
        match q {
            Quality::Fast => pipeline::Quality::Fast,
            Quality::Balanced => pipeline::Quality::Balanced,
            Quality::Best => pipeline::Quality::Best,
        }
    }
}

/// Refuses held-out views smaller than the window of the SSIM the prior reports on them
/// (11 × 11), before any training: they would train fully and then fail. Names the frame's
/// image and the largest `--downscale` that keeps the window.
pub fn check_heldout_size(scene: &data::Scene, downscale: u32) -> Result<()> {
    let window = render::losses::SSIM_WINDOW as u32;
    for &i in &scene.heldout {
        let f = &scene.frames[i];
        let k = &f.intrinsics;
        if k.width >= window && k.height >= window {
            continue;
        }
        let (w, h) = data::image::image_size(&f.image_path)?;
        let most = w.min(h) / window;
        let fix = if most >= 1 {
            format!("use --downscale {most} or less")
        } else {
            format!("the images themselves are smaller than {window}×{window}; use larger ones")
        };
        anyhow::bail!(
            "{}: held-out frame {} is {}×{} at --downscale {downscale} ({w}×{h} in the file), smaller than the \
             {window}×{window} window of the SSIM the prior reports on the held-out views; {fix}",
            f.image_path.display(),
            f.name,
            k.width,
            k.height
        );
    }
    Ok(())
}

/// The frozen prior of a run folder (its prior.safetensors) or of the file itself,
/// refused when it was trained on another capture than `scene` ([`::prior::Prior::check_scene`]).
pub fn load_prior(path: &Path, scene: &data::Scene) -> Result<::prior::Prior> {
    let file = if path.is_dir() { path.join("prior.safetensors") } else { path.to_path_buf() };
    let p = ::prior::Prior::load(&file).with_context(|| format!("loading {}", file.display()))?;
    p.check_scene(scene).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(p)
}

/// A prior configuration file: the keys that differ from its `base` preset (`fallback`
/// when it names none; a run folder's whole `config.toml` works too), as layers.
pub fn read_prior_config(path: &Path, fallback: Preset) -> Result<stage::Layered<::prior::config::PriorConfig>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(::prior::config::PriorConfig::layered_file(&text, &path.display().to_string(), fallback.prior())?)
}

/// A surface configuration file: the keys that differ from its `base` preset (`fallback`
/// when it names none; a run folder's whole `config.toml` works too), as layers.
pub fn read_surface_config(path: &Path, fallback: Preset) -> Result<stage::Layered<::surface::SurfaceConfig>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    ::surface::SurfaceConfig::layered_file(&text, &path.display().to_string(), fallback.surface())
        .map_err(anyhow::Error::msg)
}

#[cfg(test)]
mod tests {
    /// Every configuration shipped in `configs/` parses and validates as the stage its
    /// name says (`prior-*.toml`, `surface-*.toml`).
    #[test]
    fn shipped_configs_parse() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("prior-") {
                super::read_prior_config(&path, super::Preset::Indoor).unwrap();
            } else if name.starts_with("surface-") {
                super::read_surface_config(&path, super::Preset::Indoor).unwrap();
            } else {
                panic!("{name}: configs/ files are named prior-*.toml or surface-*.toml");
            }
            seen += 1;
        }
        assert!(seen >= 2, "{seen} configurations in {}", dir.display());
    }

    /// The shipped trusted-prior file is exactly what `reconstruct` applies to the indoor
    /// preset when it finds the prior sharp, so the two cannot drift apart.
    #[test]
    fn trusted_prior_file_is_the_indoor_preset_trusting_the_prior() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/surface-trusted-prior.toml");
        // Its `base` is the indoor preset whatever the command's preset.
        let file = super::read_surface_config(&path, super::Preset::Object).unwrap();
        let mut c = ::surface::SurfaceConfig::preset(::surface::Preset::Indoor);
        c.trust_prior();
        assert_eq!(file.config.to_toml(), c.to_toml());
        assert_eq!(file.origin("lambda_sigma"), format!("file {}", path.display()));
        assert_eq!(file.origin("iterations"), "default");
    }

    /// The fixed sets take the spellings the library's parsers take.
    #[test]
    fn value_enums_spell_as_the_library() {
        use clap::ValueEnum;
        for p in super::Preset::value_variants() {
            let name = p.to_possible_value().unwrap().get_name().to_string();
            assert!(name.parse::<::prior::config::Preset>().unwrap() == p.prior(), "{name}");
            assert!(name.parse::<::surface::Preset>().unwrap() == p.surface(), "{name}");
        }
        for q in super::Quality::value_variants() {
            let name = q.to_possible_value().unwrap().get_name().to_string();
            let parsed: pipeline::Quality = name.parse().unwrap();
            assert!(parsed == pipeline::Quality::from(*q), "{name}");
        }
    }
}
