//! `nerfprior synth`: the built-in scenes with their exact ground truth.

use anyhow::{Context, Result};
use clap::ValueEnum;
use std::path::PathBuf;

#[derive(Clone, Copy, ValueEnum)]
pub enum SynthKind {
    /// An indoor room seen from inside, like a hand-held scan.
    Room,
    /// An object on a textured ground, seen from cameras on a sphere.
    Object,
}

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Which scene.
    #[arg(value_enum)]
    kind: SynthKind,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of views [default: 80 for room, 60 for object].
    #[arg(long)]
    views: Option<usize>,
    /// Image width in pixels.
    #[arg(long, default_value_t = 320)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Random seed (textures, camera jitter, furniture placement).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The object scene only: photograph this mesh (OBJ or PLY, e.g.
    /// ../shared/data/meshes/bunny.obj) instead of the composite object; it gets a solid
    /// colour texture, stands on the ground and is its own exact ground truth.
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Which axis of the mesh file points up (x, y or z).
    #[arg(long, default_value = "y")]
    up: synth::UpAxis,
    /// The mesh's largest extent in the scene, metres (at most 1.2).
    #[arg(long, default_value_t = 0.6)]
    size: f64,
    /// The object scene only: the range of the cameras' elevation angle above the
    /// horizontal through the object's mid-height, LOW,HIGH in degrees [default: 15,70]
    /// (lower cameras see more sky behind the object).
    #[arg(long, value_parser = parse_elevation)]
    elevation: Option<(f64, f64)>,
}

/// `LOW,HIGH` in degrees, 0 ≤ LOW < HIGH ≤ 89 (a command-line value parser).
fn parse_elevation(text: &str) -> Result<(f64, f64), String> {
    let bad = || format!("expected LOW,HIGH in degrees with 0 ≤ LOW < HIGH ≤ 89, got '{text}'");
    let (lo, hi) = text.split_once(',').ok_or_else(bad)?;
    let (lo, hi): (f64, f64) = (lo.trim().parse().map_err(|_| bad())?, hi.trim().parse().map_err(|_| bad())?);
    if !(0.0..=89.0).contains(&lo) || !(0.0..=89.0).contains(&hi) || lo >= hi {
        return Err(bad());
    }
    Ok((lo, hi))
}

/// The scene's configuration with the sizes and seed asked for.
fn config(args: &SynthArgs) -> synth::SynthConfig {
    let mut cfg = match args.kind {
        SynthKind::Room => synth::SynthConfig::room(),
        SynthKind::Object => synth::SynthConfig::object(),
    };
    if let Some(v) = args.views {
        cfg.views = v;
    }
    cfg.width = args.width;
    cfg.height = args.height;
    cfg.seed = args.seed;
    cfg
}

/// The largest image side the loaders read back (transforms.json's `w` and `h`).
const MAX_SIDE: u32 = 65535;

pub fn run(args: SynthArgs) -> Result<()> {
    let mut cfg = config(&args);
    anyhow::ensure!(cfg.views >= 1, "--views {}: a scene needs at least one view", cfg.views);
    for (flag, v) in [("--width", cfg.width), ("--height", cfg.height)] {
        anyhow::ensure!(v >= 1, "{flag} {v}: an image needs at least one pixel each way");
    }
    geom::MemoryBudget::get()
        .and_then(|b| {
            let what = format!("--views {} --width {} --height {}", cfg.views, cfg.width, cfg.height);
            b.check(&format!("{what}: the rendered views"), cfg.memory_bytes())
        })
        .map_err(anyhow::Error::msg)?;
    for (flag, v) in [("--width", cfg.width), ("--height", cfg.height)] {
        anyhow::ensure!(
            v <= MAX_SIDE,
            "{flag} {v}: an image side is at most {MAX_SIDE} pixels (the largest the loaders read)"
        );
    }
    match (args.elevation, args.kind) {
        (Some(_), SynthKind::Room) => {
            anyhow::bail!("--elevation places the object scene's cameras: the room's are inside it")
        }
        (Some(e), SynthKind::Object) => cfg.elevation_deg = e,
        (None, _) => {}
    }
    let scene = match (&args.mesh, args.kind) {
        (None, _) => synth::generate(&cfg),
        (Some(path), SynthKind::Object) => {
            synth::generate_object(&cfg, &synth::ObjectMesh::load(path, args.up, args.size)?)
        }
        (Some(_), SynthKind::Room) => {
            anyhow::bail!("--mesh places a mesh in the object scene: use `nerfprior synth object --mesh …`")
        }
    };
    let out = &args.out;
    let summary = synth::write(&scene, out).with_context(|| format!("writing the scene to {}", out.display()))?;
    println!("{summary}");
    Ok(())
}
