//! `nerfprior`: the command-line front end. It parses arguments, calls one library
//! function per command and maps errors to exit codes (1 for bad input or a failed run,
//! 2 for bad usage, as clap does). All logic lives in the library crates.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "nerfprior",
    version,
    about = "Surface reconstruction of rooms and objects from posed photographs, with a NeRF prior (NeRFPrior, CVPR 2025)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthKind {
    /// An indoor room seen from inside, like a hand-held scan.
    Room,
    /// An object on a textured ground, seen from cameras on a sphere.
    Object,
}

#[derive(Subcommand)]
enum Command {
    /// Detect a dataset's format and print its frames, cameras, bounds, normalisation, cues and warnings.
    Inspect {
        /// A dataset folder or file (transforms*.json, cameras.npz, COLMAP model, Neural RGB-D, 7-Scenes frames).
        path: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Integer image downscale factor (1 = full resolution).
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Hold out every N-th frame for evaluation (0 = none) unless the dataset has a test split.
        #[arg(long, default_value_t = 8)]
        holdout_every: usize,
    },
    /// Generate a built-in synthetic scene with exact ground truth (images, depth, normals,
    /// masks, mesh), written as transforms.json and in the MonoSDF layout (DIR/monosdf).
    Synth {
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
    },
    /// Score a mesh against a ground-truth mesh with a named protocol (world frame, metres
    /// for rooms): accuracy, completeness, Chamfer, normal consistency, precision, recall,
    /// F-score, and the same on objects alone when the ground truth has part labels.
    Eval {
        /// The predicted mesh (.ply or .obj).
        #[arg(long)]
        mesh: PathBuf,
        /// The ground-truth mesh (.ply or .obj).
        #[arg(long)]
        gt: PathBuf,
        /// The dataset whose cameras (and bounds) cull both meshes; needed by neural-rgbd and replica.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// neural-rgbd, replica, scannet or dtu-like.
        #[arg(long)]
        protocol: String,
        /// neural-rgbd: views in which a vertex must be observed for its faces to count [default: 1].
        #[arg(long)]
        min_views: Option<u32>,
        /// Seed of the surface sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Where the metrics JSON is written [default: MESH with extension .eval.json].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Train the NeRF prior (TensoRF-style radiance field) on a dataset; writes the frozen
    /// prior, checkpoints, held-out renders and metrics.json into the output folder.
    Prior {
        /// The dataset (any supported format).
        data: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// indoor or object [default: from where the cameras are].
        #[arg(long)]
        preset: Option<String>,
        /// A full configuration file (TOML, every field; see crates/prior/presets) used instead of the preset.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Training iterations [default: the preset's].
        #[arg(long)]
        iters: Option<usize>,
        /// Rays per batch [default: the preset's].
        #[arg(long)]
        batch: Option<usize>,
        /// Integer image downscale factor.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Continue from the checkpoint in the output folder.
        #[arg(long)]
        resume: bool,
        /// Steps between checkpoints.
        #[arg(long, default_value_t = 500)]
        checkpoint_every: usize,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Train the surface (SDF by NeuS volume rendering) with the prior's density and colour
    /// as supervision; writes the model, checkpoints, held-out renders, mesh.ply (world
    /// frame, vertex colours) and metrics.json into the output folder.
    Surface {
        /// The dataset (any supported format).
        data: PathBuf,
        /// A prior run folder (from `nerfprior prior`); without it the prior terms are off.
        #[arg(long)]
        prior: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// indoor or object [default: from where the cameras are].
        #[arg(long)]
        preset: Option<String>,
        /// A full configuration file (TOML, every field; see crates/surface/presets) used instead of the preset.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Training iterations [default: the preset's].
        #[arg(long)]
        iters: Option<usize>,
        /// Rays per batch [default: the preset's].
        #[arg(long)]
        batch: Option<usize>,
        /// SDF network: grid (hash grid + small MLP) or neus-mlp (the paper's 8×256 MLP, much slower on CPU) [default: the config's, grid].
        #[arg(long)]
        field: Option<String>,
        /// Integer image downscale factor.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Continue from the checkpoint in the output folder.
        #[arg(long)]
        resume: bool,
        /// Steps between checkpoints.
        #[arg(long, default_value_t = 250)]
        checkpoint_every: usize,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Extract a mesh from a surface run folder by marching cubes (block-wise, so large
    /// resolutions need memory only for the output), in the dataset's world frame.
    Mesh {
        /// A surface run folder (holding model.safetensors).
        run: PathBuf,
        /// Grid points along the longest side of the scene box.
        #[arg(long, default_value_t = 512)]
        res: usize,
        /// Vertex colours from the colour field (seen along the inward normal).
        #[arg(long)]
        colors: bool,
        /// Drop connected pieces with fewer faces than this fraction of the largest (0 keeps all).
        #[arg(long, default_value_t = 0.0)]
        min_piece: f64,
        /// Output PLY [default: RUN/mesh_RES.ply].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Fuse a dataset's metric depth maps (RGB-D sensors, synthetic depth) into a TSDF and
    /// extract its surface (world frame): the reference a `+depth` reconstruction is
    /// compared with where no scanned ground truth exists.
    Tsdf {
        /// The dataset (any supported format with metric depth).
        data: PathBuf,
        /// Output PLY.
        #[arg(long)]
        out: PathBuf,
        /// Voxel edge (world units, metres for rooms).
        #[arg(long, default_value_t = 0.02)]
        voxel: f64,
        /// Truncation distance (world units) [default: 3 voxels].
        #[arg(long)]
        truncation: Option<f64>,
        /// Integer downscale factor of the depth maps.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
    },
    /// Picture a mesh from a dataset's cameras (PNG per view; normals as colours, or vertex
    /// colours with --colors), to look at a reconstruction beside the photographs.
    View {
        /// The mesh (PLY or OBJ, world frame of the dataset).
        mesh: PathBuf,
        /// The dataset whose cameras to use.
        #[arg(long)]
        scene: PathBuf,
        /// Frame indices (comma-separated) [default: the held-out views].
        #[arg(long, value_delimiter = ',')]
        frames: Vec<usize>,
        /// Shade with the mesh's vertex colours instead of its normals.
        #[arg(long)]
        colors: bool,
        /// Colour the mesh by its signed distance to this ground-truth mesh (world frame):
        /// white on it, red in front of it (the side its normals face), blue behind.
        #[arg(long, conflicts_with = "colors")]
        error_to: Option<PathBuf>,
        /// Distance (world units, metres for rooms) at which --error-to's colours saturate.
        #[arg(long, default_value_t = 0.05, requires = "error_to")]
        error_scale: f64,
        /// Output folder for NAME_mesh.png files.
        #[arg(long)]
        out: PathBuf,
    },
    /// Benchmarks, each figure next to a reference measured in the same run.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// The main job on the built-in room: generate it (with its exact ground truth), train
    /// the prior, train the surface, extract the mesh and score it (neural-rgbd protocol).
    /// Running it again after an interruption resumes where it stopped.
    Demo {
        /// Output folder (scene/, prior/, surface/, metrics.json, report.html).
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
        /// fast (≈ 10–14 min on 2 cores), balanced (2× surface iterations) or best (4×).
        #[arg(long, default_value = "fast")]
        quality: String,
    },
    /// How well visibility checks tell whether a surface point is seen from a source view,
    /// against the truth from the scene's metric depth (the paper's Fig. 5): the prior's
    /// local rendering (Eq. 5–6), the projection-colour comparison and patch NCC.
    VisibilityCheck {
        /// A dataset with metric depth maps (e.g. the built-in room).
        data: PathBuf,
        /// The prior's run folder (or its prior.safetensors).
        #[arg(long)]
        prior: PathBuf,
        /// Reference points (random training pixels with depth).
        #[arg(long, default_value_t = 4000)]
        points: usize,
        /// Source views per reference view.
        #[arg(long, default_value_t = 3)]
        k: usize,
        /// nearest (the K views training uses) or random (K random training views: wider
        /// baselines, more occlusion).
        #[arg(long, default_value = "random")]
        sources: String,
        /// Half-length Δ of the prior's rendered interval (normalised units).
        #[arg(long, default_value_t = 0.1)]
        delta: f32,
        /// Samples M in the interval.
        #[arg(long, default_value_t = 64)]
        samples: usize,
        /// Colour threshold t0 (mean absolute RGB difference in [0, 1]).
        #[arg(long, default_value_t = 0.02)]
        t0: f32,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// What a trained prior says of the scene along random training rays: the fraction it
    /// stops inside its box, how many of those at the box face they leave by, and how
    /// sharply (the opacity's 0.1 → 0.9 rise), and the surface start and prior trust
    /// `reconstruct` would choose from them.
    Survey {
        /// The dataset the prior was trained on.
        data: PathBuf,
        /// The prior's run folder (or its prior.safetensors).
        #[arg(long)]
        prior: PathBuf,
        /// Training rays to ask.
        #[arg(long, default_value_t = 4096)]
        rays: usize,
        /// Image downscale factor the prior was trained at.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Random seed of the rays (reconstruct surveys with its own --seed).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The rows of the paper's Table 5 at one budget (base; base+mv+depth; prior; base+prior;
    /// base+prior+mv; full-no-eikonal; full), each scored against the ground truth.
    Ablate {
        /// The dataset.
        data: PathBuf,
        /// Output folder (prior/, rows/NAME/, ablation.json); finished rows are kept.
        #[arg(long)]
        out: PathBuf,
        /// Ground-truth mesh [default: DATA/mesh_gt.ply, as the built-in scenes write it].
        #[arg(long)]
        gt: Option<PathBuf>,
        /// Surface iterations of every row [default: the preset's].
        #[arg(long)]
        budget: Option<usize>,
        /// Prior iterations [default: the preset's].
        #[arg(long)]
        prior_iters: Option<usize>,
        /// indoor or object [default: from where the cameras are].
        #[arg(long)]
        preset: Option<String>,
        /// A surface configuration (TOML) to start every row from, instead of the preset.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Only these rows (comma-separated).
        #[arg(long, value_delimiter = ',')]
        rows: Vec<String>,
        /// Evaluation protocol.
        #[arg(long, default_value = "neural-rgbd")]
        protocol: String,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print {"rows": [...]} as JSON instead of Markdown.
        #[arg(long)]
        json: bool,
    },
    /// Build (again) the self-contained report.html of a reconstruct or demo run folder.
    Report {
        /// The run folder (the --out of reconstruct or demo).
        run: PathBuf,
        /// The dataset, to orient the 3D view with its cameras' up [default: +z up].
        #[arg(long)]
        scene: Option<PathBuf>,
    },
    /// Reconstruct a dataset end to end: prior, surface, mesh (OUT/surface/mesh.ply, world
    /// frame, vertex colours), and the evaluation when --gt is given. Each stage is skipped
    /// when its finished output exists, so the same command resumes an interrupted run.
    Reconstruct {
        /// The dataset (any supported format).
        data: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// indoor or object [default: from where the cameras are].
        #[arg(long)]
        preset: Option<String>,
        /// Ground-truth mesh (world frame) to evaluate against.
        #[arg(long)]
        gt: Option<PathBuf>,
        /// Evaluation protocol for --gt: neural-rgbd, replica, scannet, dtu-like.
        #[arg(long, default_value = "neural-rgbd")]
        protocol: String,
        /// Integer image downscale factor.
        #[arg(long, default_value_t = 1)]
        downscale: u32,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// fast, balanced (2× surface iterations, 384³ mesh) or best (4×, 512³).
        #[arg(long, default_value = "fast")]
        quality: String,
        /// Prior iterations [default: the preset's, scaled by --quality].
        #[arg(long)]
        prior_iters: Option<usize>,
        /// Surface iterations [default: the preset's, scaled by --quality].
        #[arg(long)]
        surface_iters: Option<usize>,
        /// Marching-cubes resolution (points along the longest side) [default: 256, more with --quality].
        #[arg(long)]
        mesh_res: Option<usize>,
        /// Prior configuration file (TOML, as in a prior run's config.toml) instead of the preset; --quality does not scale it.
        #[arg(long)]
        prior_config: Option<PathBuf>,
        /// Surface configuration file (TOML, as in a surface run's config.toml) instead of the preset; --quality does not scale it.
        #[arg(long)]
        surface_config: Option<PathBuf>,
        /// Use the dataset's metric depth maps (RGB-D captures): as supervision of the surface (the paper's "+depth") and of the prior (its depth_weight, 0.1 unless the prior configuration sets one).
        #[arg(long)]
        sensor_depth: bool,
        /// Supervise the surface with the dataset's monocular cues (the paper's "+mono", after MonoSDF): its depth maps up to a per-image scale and shift, and its normals (e.g. MonoSDF's *_depth.npy and *_normal.npy).
        #[arg(long)]
        mono: bool,
        /// Train the surface preset as it is, without the changes the trained prior's survey calls for (an inverted start where the prior stops nearly every training ray inside its box, or most of those it stops at the box's far faces, and the cameras were taken for an object capture; the prior's geometry trusted where its rays stop sharply).
        #[arg(long)]
        keep_preset: bool,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Engine hot paths: SDF field, NeuS MLP, TensoRF lookup, dense layers vs plain gemm, hash grid vs pure gather.
    Engine {
        /// Measure only this many threads [default: 1 and 2].
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON object {"results": [...]}.
        #[arg(long)]
        json: bool,
        /// Batch size factor (1.0 = the documented sizes; smaller for a quick look).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
    },
}

/// Whether the indoor presets apply: `--preset` when given, else where the cameras are.
fn is_indoor(path: &std::path::Path, preset: Option<&str>, downscale: u32) -> Result<bool> {
    Ok(match preset {
        Some("indoor") => true,
        Some("object") => false,
        Some(p) => anyhow::bail!("unknown preset '{p}' (expected indoor or object)"),
        None => {
            let opts = data::LoadOptions { decode: false, downscale, ..Default::default() };
            data::load(path, &opts)?.kind == data::SceneKind::Indoor
        }
    })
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

fn synth_config(kind: SynthKind, views: Option<usize>, width: u32, height: u32, seed: u64) -> synth::SynthConfig {
    let mut cfg = match kind {
        SynthKind::Room => synth::SynthConfig::room(),
        SynthKind::Object => synth::SynthConfig::object(),
    };
    if let Some(v) = views {
        cfg.views = v;
    }
    cfg.width = width;
    cfg.height = height;
    cfg.seed = seed;
    cfg
}

fn inspect(path: &std::path::Path, opts: &data::LoadOptions) -> Result<data::inspect::Inspection> {
    let scene = data::load(path, opts)?;
    Ok(data::inspect::Inspection::of(&scene))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Inspect { path, json, downscale, holdout_every } => {
            let opts = data::LoadOptions { downscale, decode: false, holdout_every, ..Default::default() };
            let report = inspect(&path, &opts)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{report}");
            }
        }
        Command::Synth { kind, out, views, width, height, seed, mesh, up, size, elevation } => {
            let mut cfg = synth_config(kind, views, width, height, seed);
            match (elevation, kind) {
                (Some(_), SynthKind::Room) => {
                    anyhow::bail!("--elevation places the object scene's cameras: the room's are inside it")
                }
                (Some(e), SynthKind::Object) => cfg.elevation_deg = e,
                (None, _) => {}
            }
            let scene = match (&mesh, kind) {
                (None, _) => synth::generate(&cfg),
                (Some(path), SynthKind::Object) => {
                    synth::generate_object(&cfg, &synth::ObjectMesh::load(path, up, size)?)
                }
                (Some(_), SynthKind::Room) => {
                    anyhow::bail!("--mesh places a mesh in the object scene: use `nerfprior synth object --mesh …`")
                }
            };
            let summary =
                synth::write(&scene, &out).with_context(|| format!("writing the scene to {}", out.display()))?;
            println!("{summary}");
        }
        Command::Eval { mesh, gt, scene, protocol, min_views, seed, out, json } => {
            let mut protocol: eval::Protocol = protocol.parse()?;
            if let (Some(n), eval::Protocol::NeuralRgbd(p)) = (min_views, &mut protocol) {
                p.min_views = n;
            }
            let (views, bounds) = match &scene {
                Some(path) => {
                    let s =
                        data::load(path, &data::LoadOptions { decode: false, holdout_every: 0, ..Default::default() })?;
                    (s.frames.iter().map(|f| eval::View::new(f.intrinsics, f.pose)).collect(), Some(s.bounds))
                }
                None => (Vec::new(), None),
            };
            let metrics = eval::evaluate_files(&mesh, &gt, &views, bounds, &protocol, seed)?;
            let text = serde_json::to_string_pretty(&metrics)?;
            let out = out.unwrap_or_else(|| mesh.with_extension("eval.json"));
            geom::write_atomic(&out, text.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
            if json {
                println!("{text}");
            } else {
                println!("{metrics}");
                println!("metrics written to {}", out.display());
            }
        }
        Command::Prior {
            data: path,
            out,
            preset,
            config: config_file,
            iters,
            batch,
            downscale,
            resume,
            checkpoint_every,
            seed,
        } => {
            let scene = data::load(&path, &data::LoadOptions { downscale, ..Default::default() })?;
            let preset = match preset {
                Some(p) => p.parse()?,
                None if scene.kind == data::SceneKind::Indoor => prior::config::Preset::Indoor,
                None => prior::config::Preset::Object,
            };
            let mut config = match &config_file {
                Some(f) => read_prior_config(f)?,
                None => prior::config::PriorConfig::preset(preset),
            };
            if let Some(n) = iters {
                config.iterations = n;
            }
            if let Some(b) = batch {
                config.batch_rays = b;
            }
            let opts = prior::run::RunOptions {
                out: out.clone(),
                config,
                seed,
                resume,
                checkpoint_every,
                renders: true,
                quiet: false,
            };
            let m = prior::run::run(&scene, &opts)?;
            println!("{}", serde_json::to_string_pretty(&m)?);
            println!("prior written to {}", out.join("prior.safetensors").display());
        }
        Command::Surface {
            data: path,
            prior: prior_dir,
            out,
            preset,
            config: config_file,
            iters,
            batch,
            field,
            downscale,
            resume,
            checkpoint_every,
            seed,
        } => {
            let scene = data::load(&path, &data::LoadOptions { downscale, ..Default::default() })?;
            let preset: surface::Preset = match preset {
                Some(p) => p.parse().map_err(anyhow::Error::msg)?,
                None if scene.kind == data::SceneKind::Indoor => surface::Preset::Indoor,
                None => surface::Preset::Object,
            };
            let mut config = match &config_file {
                Some(f) => read_surface_config(f)?,
                None => surface::SurfaceConfig::preset(preset),
            };
            if let Some(n) = iters {
                config.iterations = n;
            }
            if let Some(f) = &field {
                config.field = f.parse().map_err(anyhow::Error::msg)?;
            }
            if let Some(b) = batch {
                config.batch_rays = b;
            }
            let prior = match &prior_dir {
                Some(d) => {
                    let p = d.join("prior.safetensors");
                    Some(prior::Prior::load(&p).with_context(|| format!("loading the prior {}", p.display()))?)
                }
                None => None,
            };
            let opts = surface::RunOptions {
                out: out.clone(),
                config,
                seed,
                resume,
                checkpoint_every,
                renders: true,
                quiet: false,
            };
            let m = surface::run(&scene, prior.as_ref(), &opts)?;
            println!("{}", serde_json::to_string_pretty(&m)?);
            println!("mesh written to {}", out.join("mesh.ply").display());
        }
        Command::Tsdf { data: path, out, voxel, truncation, downscale } => {
            let scene = data::load(&path, &data::LoadOptions { downscale, holdout_every: 0, ..Default::default() })?;
            let opts = pipeline::tsdf::TsdfOptions { voxel, truncation: truncation.unwrap_or(3.0 * voxel) };
            let vol = pipeline::tsdf::fuse(&scene, &opts)?;
            let m = pipeline::tsdf::extract(&vol)?;
            if m.faces.is_empty() {
                anyhow::bail!("{}: the fused depth has no surface inside the scene bounds", path.display());
            }
            geom::ply::write(&out, &m)?;
            println!(
                "{}: {} vertices, {} faces from a {}×{}×{} volume ({:.1} % observed), voxel {voxel}, truncation {}",
                out.display(),
                m.vertices.len(),
                m.faces.len(),
                vol.dims[0],
                vol.dims[1],
                vol.dims[2],
                100.0 * vol.observed_fraction(),
                opts.truncation
            );
        }
        Command::Mesh { run: dir, res, colors, min_piece, out } => {
            anyhow::ensure!(
                res >= 8,
                "--res {res}: the mesh needs at least 8 grid points along the box's longest side"
            );
            anyhow::ensure!(
                (0.0..=1.0).contains(&min_piece),
                "--min-piece {min_piece}: a fraction of the largest piece's faces, in [0, 1]"
            );
            let model = dir.join("model.safetensors");
            let (field, norm) = surface::load_model(&model).with_context(|| format!("loading {}", model.display()))?;
            let t = std::time::Instant::now();
            let mut m = surface::extract_mesh(&field, &norm, res, colors)?;
            if min_piece > 0.0 {
                let (clean, removed) = mesh::remove_small_components(&m, min_piece);
                println!("removed {removed} small pieces");
                m = clean;
            }
            anyhow::ensure!(
                !m.faces.is_empty(),
                "{}: the SDF has no zero crossing inside its box at --res {res}: no surface to write",
                model.display()
            );
            let out = out.unwrap_or_else(|| dir.join(format!("mesh_{res}.ply")));
            geom::ply::write(&out, &m)?;
            println!(
                "{} vertices, {} faces in {:.1} s -> {}",
                m.vertices.len(),
                m.faces.len(),
                t.elapsed().as_secs_f64(),
                out.display()
            );
        }
        Command::View { mesh: mesh_path, scene: scene_path, frames, colors, error_to, error_scale, out } => {
            let mut m = geom::read_mesh(&mesh_path)?;
            anyhow::ensure!(
                error_scale.is_finite() && error_scale > 0.0,
                "--error-scale must be a positive distance (got {error_scale})"
            );
            if let Some(gt_path) = &error_to {
                let gt = geom::read_mesh(gt_path)?;
                anyhow::ensure!(
                    !gt.faces.is_empty(),
                    "{}: the mesh has no faces to measure against",
                    gt_path.display()
                );
                // Reference samples about scale/20 apart.
                let density = 400.0 / (error_scale * error_scale);
                m.colors = Some(eval::view::error_colors(&m, &gt, error_scale, density));
                println!(
                    "coloured by the distance to {}: white on it, red in front, blue behind, saturated at {error_scale}",
                    gt_path.display()
                );
            }
            let scene = data::load(&scene_path, &data::LoadOptions { decode: false, ..Default::default() })?;
            let bvh = geom::Bvh::build(&m);
            geom::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let frames = if frames.is_empty() { scene.heldout.clone() } else { frames };
            let shading =
                if colors || error_to.is_some() { eval::view::Shading::Colors } else { eval::view::Shading::Normals };
            for i in frames {
                let f = scene
                    .frames
                    .get(i)
                    .with_context(|| format!("frame {i}: the scene has {} frames", scene.frames.len()))?;
                let p = out.join(format!("{}_mesh.png", f.name));
                pipeline::write_mesh_view(&m, &bvh, f, shading, &p)?;
                println!("{}", p.display());
            }
        }
        Command::Bench { what: BenchWhat::Engine { threads, json, scale } } => {
            let counts = match threads {
                Some(t) => vec![t],
                None => vec![1, 2],
            };
            let mut results = Vec::new();
            for t in counts {
                let r = engine::bench::run(t, scale);
                if !json {
                    print!("{r}");
                }
                results.push(r);
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&engine::bench::BenchReport { results })?);
            }
        }
        Command::VisibilityCheck {
            data: path,
            prior: prior_path,
            points,
            k,
            sources,
            delta,
            samples,
            t0,
            seed,
            json,
        } => {
            let spread = match sources.as_str() {
                "nearest" => surface::multiview::Sources::Nearest,
                "random" => surface::multiview::Sources::Random,
                other => anyhow::bail!("unknown --sources '{other}' (expected nearest or random)"),
            };
            let scene = data::load(&path, &data::LoadOptions::default())?;
            let frozen = load_prior(&prior_path)?;
            let check = surface::multiview::Check { delta, samples, t0 };
            let r = surface::multiview::evaluate_visibility(&scene, &frozen, &check, k, spread, points, seed)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{r}");
            }
        }
        Command::Survey { data: path, prior: prior_path, rays, downscale, seed, json } => {
            if rays == 0 {
                anyhow::bail!("--rays must be at least 1");
            }
            let scene = data::load(&path, &data::LoadOptions { decode: false, downscale, ..Default::default() })?;
            let frozen = load_prior(&prior_path)?;
            let s = prior::survey::survey(&frozen, &scene, rays, seed)
                .ok_or_else(|| anyhow::anyhow!("{}: no training views to survey", path.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!("{s}");
                println!(
                    "fills the view: {}; runs to the box's far faces: {}; sharp: {}",
                    if s.fills_view() { "yes" } else { "no" },
                    if s.runs_to_faces() { "yes" } else { "no" },
                    if s.sharp() { "yes" } else { "no" }
                );
            }
        }
        Command::Ablate { data: path, out, gt, budget, prior_iters, preset, config, rows, protocol, seed, json } => {
            let indoor = is_indoor(&path, preset.as_deref(), 1)?;
            let gt = gt.unwrap_or_else(|| path.join("mesh_gt.ply"));
            if !gt.is_file() {
                anyhow::bail!("{}: no ground-truth mesh (give one with --gt)", gt.display());
            }
            let mut surf = match &config {
                Some(p) => read_surface_config(p)?,
                None => surface::SurfaceConfig::preset(if indoor {
                    surface::Preset::Indoor
                } else {
                    surface::Preset::Object
                }),
            };
            if let Some(n) = budget {
                surf.iterations = n;
            }
            let mut prior_cfg = prior::config::PriorConfig::preset(if indoor {
                prior::config::Preset::Indoor
            } else {
                prior::config::Preset::Object
            });
            if let Some(n) = prior_iters {
                prior_cfg.iterations = n;
            }
            let opts = pipeline::ablate::AblateOptions {
                out,
                prior: prior_cfg,
                surface: surf,
                gt,
                protocol: protocol.parse()?,
                downscale: 1,
                seed,
                rows,
                quiet: false,
            };
            let table = pipeline::ablate::ablate(&path, &opts)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "rows": table }))?);
            } else {
                print!("{}", pipeline::ablate::markdown(&table));
            }
        }
        Command::Report { run, scene } => {
            let up = match &scene {
                Some(p) => Some(pipeline::camera_up(&data::load(
                    p,
                    &data::LoadOptions { decode: false, ..Default::default() },
                )?)),
                None => None,
            };
            let title = format!("nerfprior: {}", run.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
            let page = report::write(&run, &report::Options { up, title, ..Default::default() })?;
            println!("{}", page.display());
        }
        Command::Demo { out, quality } => {
            let quality: pipeline::Quality = quality.parse()?;
            let scene_dir = out.join("scene");
            let t = std::time::Instant::now();
            if !scene_dir.join("transforms.json").exists() {
                let summary = synth::write(&synth::generate(&synth::SynthConfig::room()), &scene_dir)
                    .with_context(|| format!("writing the scene to {}", scene_dir.display()))?;
                println!("{summary}");
                println!("generated in {:.1} s\n", t.elapsed().as_secs_f64());
            }
            let mut opts = pipeline::Options {
                out: out.clone(),
                prior: prior::config::PriorConfig::preset(prior::config::Preset::Indoor),
                surface: surface::SurfaceConfig::preset(surface::Preset::Indoor),
                gt: Some(scene_dir.join("mesh_gt.ply")),
                protocol: "neural-rgbd".parse()?,
                downscale: 1,
                seed: 0,
                quiet: false,
                adapt: pipeline::Adapt::AUTO,
            };
            quality.apply(&mut opts.prior, &mut opts.surface);
            let report = pipeline::reconstruct(&scene_dir, &opts)?;
            println!("{report}");
            println!("total {:.0} s; figures in {}", t.elapsed().as_secs_f64(), out.join("metrics.json").display());
        }
        Command::Reconstruct {
            data: path,
            out,
            preset,
            gt,
            protocol,
            downscale,
            seed,
            quality,
            prior_iters,
            surface_iters,
            mesh_res,
            prior_config,
            surface_config,
            sensor_depth,
            mono,
            keep_preset,
        } => {
            let quality: pipeline::Quality = quality.parse()?;
            let indoor = is_indoor(&path, preset.as_deref(), downscale)?;
            let mut opts = pipeline::Options {
                out: out.clone(),
                prior: prior::config::PriorConfig::preset(if indoor {
                    prior::config::Preset::Indoor
                } else {
                    prior::config::Preset::Object
                }),
                surface: surface::SurfaceConfig::preset(if indoor {
                    surface::Preset::Indoor
                } else {
                    surface::Preset::Object
                }),
                gt,
                protocol: protocol.parse()?,
                downscale,
                seed,
                quiet: false,
                adapt: if keep_preset || surface_config.is_some() {
                    pipeline::Adapt::default()
                } else {
                    pipeline::Adapt { start: preset.is_none(), trust: !sensor_depth }
                },
            };
            quality.apply(&mut opts.prior, &mut opts.surface);
            if let Some(f) = &prior_config {
                opts.prior = read_prior_config(f)?;
            }
            if let Some(f) = &surface_config {
                opts.surface = read_surface_config(f)?;
            }
            if sensor_depth {
                opts.surface.sensor_depth.enabled = true;
                if opts.prior.depth_weight == 0.0 {
                    opts.prior.depth_weight = 0.1;
                }
            }
            if mono {
                opts.surface.mono.enabled = true;
            }
            if let Some(n) = prior_iters {
                opts.prior.iterations = n;
            }
            if let Some(n) = surface_iters {
                opts.surface.iterations = n;
            }
            if let Some(n) = mesh_res {
                opts.surface.mesh_resolution = n;
            }
            let report = pipeline::reconstruct(&path, &opts)?;
            println!("{report}");
        }
    }
    Ok(())
}

/// The frozen prior of a run folder (its prior.safetensors) or of the file itself.
fn load_prior(path: &Path) -> Result<prior::Prior> {
    let file = if path.is_dir() { path.join("prior.safetensors") } else { path.to_path_buf() };
    prior::Prior::load(&file).with_context(|| format!("loading {}", file.display()))
}

/// A prior configuration file (the TOML a run folder's `config.toml` holds).
fn read_prior_config(path: &Path) -> Result<prior::config::PriorConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(prior::config::PriorConfig::from_toml(&text, &path.display().to_string())?)
}

/// A surface configuration file (the TOML a run folder's `config.toml` holds).
fn read_surface_config(path: &Path) -> Result<surface::SurfaceConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    surface::SurfaceConfig::from_toml(&text, &path.display().to_string()).map_err(anyhow::Error::msg)
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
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
                super::read_prior_config(&path).unwrap();
            } else if name.starts_with("surface-") {
                super::read_surface_config(&path).unwrap();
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
        let file = super::read_surface_config(&path).unwrap();
        let mut c = surface::SurfaceConfig::preset(surface::Preset::Indoor);
        c.trust_prior();
        assert_eq!(file.to_toml(), c.to_toml());
    }
}
