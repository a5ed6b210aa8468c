//! `nerfprior`: the command-line front end. It parses arguments, calls one library
//! function per command and maps errors to exit codes (1 for bad input or a failed run,
//! 2 for bad usage, as clap does). All logic lives in the library crates; each command's
//! arguments and the mapping onto the library are in [`commands`].

mod commands;

use clap::{Parser, Subcommand};
use commands::{ablate, bench, demo, eval, inspect, mesh, prepare, prior, reconstruct, report, surface, survey, synth};
use commands::{tsdf, view, visibility};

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

#[derive(Subcommand)]
enum Command {
    /// Detect a dataset's format and print its frames, cameras, bounds, normalisation, cues and warnings.
    Inspect(inspect::InspectArgs),
    /// Pose a folder of photographs or a video with COLMAP (frames from video by ffmpeg,
    /// the sharpest kept) and write a dataset the other commands read: DIR/images and
    /// DIR/sparse/0 (COLMAP's layout). Running it again resumes an interrupted run.
    Prepare(prepare::PrepareArgs),
    /// Generate a built-in synthetic scene with exact ground truth (images, depth, normals,
    /// masks, mesh), written as transforms.json and in the MonoSDF layout (DIR/monosdf).
    Synth(synth::SynthArgs),
    /// Score a mesh against a ground-truth mesh with a named protocol (world frame, metres
    /// for rooms): accuracy, completeness, Chamfer, normal consistency, precision, recall,
    /// F-score, and the same on objects alone when the ground truth has part labels.
    Eval(eval::EvalArgs),
    /// Train the NeRF prior (TensoRF-style radiance field) on a dataset; writes the frozen
    /// prior, checkpoints, held-out renders and metrics.json into the output folder.
    Prior(prior::PriorArgs),
    /// Train the surface (SDF by NeuS volume rendering) with the prior's density and colour
    /// as supervision; writes the model, checkpoints, held-out renders, mesh.ply (world
    /// frame, vertex colours) and metrics.json into the output folder.
    Surface(surface::SurfaceArgs),
    /// Extract a mesh from a surface run folder by marching cubes (block-wise, so large
    /// resolutions need memory only for the output), in the dataset's world frame.
    Mesh(mesh::MeshArgs),
    /// Fuse a dataset's metric depth maps (RGB-D sensors, synthetic depth) into a TSDF and
    /// extract its surface (world frame): the reference a `+depth` reconstruction is
    /// compared with where no scanned ground truth exists.
    Tsdf(tsdf::TsdfArgs),
    /// Picture a mesh from a dataset's cameras (PNG per view; normals as colours, or vertex
    /// colours with --colors), to look at a reconstruction beside the photographs.
    View(view::ViewArgs),
    /// Benchmarks, each figure next to a reference measured in the same run.
    Bench(bench::BenchArgs),
    /// The main job on the built-in room: generate it (with its exact ground truth), train
    /// the prior, train the surface, extract the mesh and score it (neural-rgbd protocol).
    /// Running it again after an interruption resumes where it stopped.
    Demo(demo::DemoArgs),
    /// How well visibility checks tell whether a surface point is seen from a source view,
    /// against the truth from the scene's metric depth (the paper's Fig. 5): the prior's
    /// local rendering (Eq. 5–6), the projection-colour comparison and patch NCC.
    VisibilityCheck(visibility::VisibilityArgs),
    /// What a trained prior says of the scene along random training rays: the fraction it
    /// stops inside its box, how many of those at the box face they leave by, and how
    /// sharply (the opacity's 0.1 → 0.9 rise), and the surface start and prior trust
    /// `reconstruct` would choose from them.
    Survey(survey::SurveyArgs),
    /// The rows of the paper's Table 5 at one budget (base; base+mv+depth; prior; base+prior;
    /// base+prior+mv; full-no-eikonal; full), each scored against the ground truth.
    Ablate(ablate::AblateArgs),
    /// Build (again) the self-contained report.html of a reconstruct or demo run folder.
    Report(report::ReportArgs),
    /// Reconstruct a dataset end to end: prior, surface, mesh (OUT/surface/mesh.ply, world
    /// frame, vertex colours), and the evaluation when --gt is given. Each stage is skipped
    /// when its finished output exists, so the same command resumes an interrupted run.
    Reconstruct(reconstruct::ReconstructArgs),
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Inspect(args) => inspect::run(args),
        Command::Prepare(args) => prepare::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Prior(args) => prior::run(args),
        Command::Surface(args) => surface::run(args),
        Command::Mesh(args) => mesh::run(args),
        Command::Tsdf(args) => tsdf::run(args),
        Command::View(args) => view::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Demo(args) => demo::run(args),
        Command::VisibilityCheck(args) => visibility::run(args),
        Command::Survey(args) => survey::run(args),
        Command::Ablate(args) => ablate::run(args),
        Command::Report(args) => report::run(args),
        Command::Reconstruct(args) => reconstruct::run(args),
    }
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli.command) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
