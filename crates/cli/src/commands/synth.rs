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
    /// The scene suite: the room and procedural rooms of every lighting and camera path,
    /// RGB-only in two layouts with the ground truth beside (one folder per member).
    Suite,
}

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Which scene.
    #[arg(value_enum)]
    kind: SynthKind,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of views [default: 80 for room, 60 for object, each member's own for suite].
    #[arg(long)]
    views: Option<usize>,
    /// Image width in pixels [default: 320; each member's own for suite].
    #[arg(long)]
    width: Option<u32>,
    /// Image height in pixels [default: 240; each member's own for suite].
    #[arg(long)]
    height: Option<u32>,
    /// The suite only: how many members (the first is the room).
    #[arg(long, default_value_t = 8)]
    scenes: usize,
    /// The suite only: a folder of OBJ/PLY meshes (e.g. ../shared/data/meshes) that the
    /// procedural rooms may place as sculptures.
    #[arg(long)]
    meshes: Option<PathBuf>,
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
        SynthKind::Object => synth::SynthConfig::object(),
        SynthKind::Room | SynthKind::Suite => synth::SynthConfig::room(),
    };
    if let Some(v) = args.views {
        cfg.views = v;
    }
    cfg.width = args.width.unwrap_or(320);
    cfg.height = args.height.unwrap_or(240);
    cfg.seed = args.seed;
    cfg
}

/// The largest image side the loaders read back (transforms.json's `w` and `h`).
const MAX_SIDE: u32 = 65535;

/// Checks a scene's sizes before rendering: at least one view and pixel, no side beyond
/// what the loaders read, memory within the budget.
pub fn check_sizes(views: usize, width: u32, height: u32, bytes: Option<u64>) -> Result<()> {
    anyhow::ensure!(views >= 1, "--views {views}: a scene needs at least one view");
    for (flag, v) in [("--width", width), ("--height", height)] {
        anyhow::ensure!(v >= 1, "{flag} {v}: an image needs at least one pixel each way");
    }
    geom::MemoryBudget::get()
        .and_then(|b| {
            let what = format!("--views {views} --width {width} --height {height}");
            b.check(&format!("{what}: the rendered views"), bytes)
        })
        .map_err(anyhow::Error::msg)?;
    for (flag, v) in [("--width", width), ("--height", height)] {
        anyhow::ensure!(
            v <= MAX_SIDE,
            "{flag} {v}: an image side is at most {MAX_SIDE} pixels (the largest the loaders read)"
        );
    }
    Ok(())
}

/// The sculptures of a `--meshes` folder: every OBJ and PLY in it, half a metre tall, in
/// name order.
pub fn read_meshes(dir: &std::path::Path) -> Result<Vec<synth::ObjectMesh>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--meshes {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj") || e.eq_ignore_ascii_case("ply")))
        .collect();
    files.sort();
    anyhow::ensure!(!files.is_empty(), "--meshes {}: no .obj or .ply files in it", dir.display());
    files.iter().map(|f| Ok(synth::ObjectMesh::load(f, synth::UpAxis::Y, 0.5)?)).collect()
}

/// The first `scenes` members of the suite of `seed`, with the sizes given on the command
/// line (`sizes`) in place of their own.
pub fn suite_members(scenes: usize, seed: u64, sizes: synth::suite::Sizes) -> Result<Vec<synth::suite::Member>> {
    anyhow::ensure!(scenes >= 1, "--scenes {scenes}: a suite needs at least one member");
    Ok(synth::suite::members(scenes, seed).into_iter().map(|m| m.resized(sizes)).collect())
}

/// Generates and writes the suite's members into `out`, each in its own folder; members
/// already written are kept. Returns each member's folder.
pub fn write_suite(
    members: &[synth::suite::Member],
    meshes: &[synth::ObjectMesh],
    out: &std::path::Path,
) -> Result<Vec<PathBuf>> {
    for m in members {
        let (v, w, h) = m.size();
        check_sizes(v, w, h, m.memory_bytes()).with_context(|| format!("suite member {}", m.name))?;
    }
    let mut dirs = Vec::new();
    for m in members {
        let dir = out.join(&m.name);
        let paths = synth::suite::MemberPaths::of(&dir);
        if !paths.is_complete() {
            let t = std::time::Instant::now();
            let scene = m.generate(meshes);
            synth::suite::write(m, &scene, &dir).with_context(|| format!("writing {}", dir.display()))?;
            let (v, w, h) = m.size();
            eprintln!("{}: {v} views of {w}×{h}, {:.1} s", dir.display(), t.elapsed().as_secs_f64());
        }
        dirs.push(dir);
    }
    Ok(dirs)
}

pub fn run(args: SynthArgs) -> Result<()> {
    if let SynthKind::Suite = args.kind {
        anyhow::ensure!(
            args.mesh.is_none() && args.elevation.is_none(),
            "--mesh and --elevation are for the object scene; the suite takes --meshes"
        );
        let sizes = synth::suite::Sizes { views: args.views, width: args.width, height: args.height };
        let members = suite_members(args.scenes, args.seed, sizes)?;
        let meshes = args.meshes.as_deref().map(read_meshes).transpose()?.unwrap_or_default();
        for d in write_suite(&members, &meshes, &args.out)? {
            println!("{}", d.display());
        }
        return Ok(());
    }
    anyhow::ensure!(args.meshes.is_none(), "--meshes is for the suite; the object scene takes one --mesh");
    let mut cfg = config(&args);
    check_sizes(cfg.views, cfg.width, cfg.height, cfg.memory_bytes())?;
    match (args.elevation, args.kind) {
        (Some(_), SynthKind::Room | SynthKind::Suite) => {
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
        (Some(_), SynthKind::Room | SynthKind::Suite) => {
            anyhow::bail!("--mesh places a mesh in the object scene: use `nerfprior synth object --mesh …`")
        }
    };
    let out = &args.out;
    let summary = synth::write(&scene, out).with_context(|| format!("writing the scene to {}", out.display()))?;
    println!("{summary}");
    Ok(())
}
