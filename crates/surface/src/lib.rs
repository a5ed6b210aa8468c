//! The surface stage (paper §3.1, §3.4; DESIGN §2.2): a signed distance field trained by
//! NeuS volume rendering, supervised by the images and by the frozen prior's density
//! (L_σ) and colour (L_c), with the eikonal regulariser; and the mesh of its zero level set.
//!
//! A run folder (`nerfprior surface DATA --prior DIR --out DIR`) holds `config.toml`,
//! `checkpoint.safetensors` (full state, written atomically every so often; `--resume`
//! continues from it), `model.safetensors` (the trained field, with the normalisation),
//! `log.jsonl`, `renders/` of the held-out views, `mesh.ply` (world frame, vertex colours)
//! and `metrics.json`.

pub mod config;
pub mod field;
pub mod losses;
pub mod multiview;
pub mod neus;
pub mod sweep;
pub mod train;

pub use config::{Preset, SurfaceConfig};
pub use field::{FieldConfig, FieldKind, SdfField};
/// The depth-consistency term and its configuration ([`losses::depth_consistency`]).
pub use losses::depth_consistency as depth;
/// `+mono` and its configuration ([`losses::mono`]).
pub use losses::mono;
pub use train::{StepLog, TrainError, Trainer};

use data::Scene;
use engine::checkpoint::Tensors;
use geom::Normalization;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// A rendered frame.
#[derive(Debug, Clone, Default)]
pub struct FrameRender {
    /// Size of the render (the frame's, or a `1/bin` of it).
    pub width: u32,
    pub height: u32,
    pub color: Vec<f32>,
    pub depth: Vec<f32>,
    pub opacity: Vec<f32>,
    pub target: Vec<f32>,
}

/// Marching cubes of `field` over its box with `res` points along the longest side, in
/// blocks; the mesh is mapped back to the world frame and optionally coloured by the colour
/// field seen head-on (along −normal).
pub fn extract_mesh(
    field: &SdfField,
    norm: &Normalization,
    res: usize,
    colors: bool,
) -> Result<geom::TriMesh, mesh::MeshError> {
    let min = field.min.map(|v| v as f64);
    let max = field.max.map(|v| v as f64);
    let grid = mesh::Grid::over(min, max, res);
    let mut m = mesh::extract(&grid, mesh::Options::default(), |p, v| {
        let flat: Vec<f32> = p.iter().flatten().copied().collect();
        field.sdf(&flat, v);
    })?;
    if colors && !m.vertices.is_empty() {
        let flat: Vec<f32> = m.vertices.iter().flatten().copied().collect();
        let h = (0..3).map(|a| (max[a] - min[a]) as f32).fold(0.0, f32::max) / res as f32 * 0.5;
        let (_, c) = field.normals_and_colors(&flat, h);
        m.colors = Some(c.chunks(3).map(|c| [0, 1, 2].map(|k| (c[k].clamp(0.0, 1.0) * 255.0).round() as u8)).collect());
    }
    for v in m.vertices.iter_mut() {
        let w = norm.to_world(glam_vec(*v));
        *v = [w.x as f32, w.y as f32, w.z as f32];
    }
    // Inverted fields (rooms) give normals towards the free space already; an object's
    // SDF is negative inside, so its normals point outwards. Nothing to flip.
    Ok(m)
}

fn glam_vec(v: [f32; 3]) -> glam::DVec3 {
    glam::DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

/// Saves the trained field with the scene's normalisation (for `nerfprior mesh`).
pub fn save_model(field: &SdfField, norm: &Normalization, path: &Path) -> Result<(), TrainError> {
    let mut t = Tensors::default();
    field.write_tensors(&mut t);
    t.metadata.insert("field_config".into(), serde_json::to_string(&field.config).unwrap_or_default());
    t.metadata.insert("normalization".into(), serde_json::to_string(norm).unwrap_or_default());
    t.save(path)?;
    Ok(())
}

/// Loads a field written by [`save_model`].
pub fn load_model(path: &Path) -> Result<(SdfField, Normalization), TrainError> {
    let t = Tensors::load(path)?;
    let bad = |k: &str| TrainError::Invalid(format!("{}: model lacks a valid '{k}'", path.display()));
    let cfg: FieldConfig = serde_json::from_str(t.metadata.get("field_config").ok_or_else(|| bad("field_config"))?)
        .map_err(|_| bad("field_config"))?;
    let norm: Normalization =
        serde_json::from_str(t.metadata.get("normalization").ok_or_else(|| bad("normalization"))?)
            .map_err(|_| bad("normalization"))?;
    norm.check().map_err(|m| TrainError::Invalid(format!("{}: {m}", path.display())))?;
    let mut f = SdfField::new(cfg, [-1.0; 3], [1.0; 3], 0);
    f.read_tensors(&t, path)?;
    Ok((f, norm))
}

/// A surface run: its folder, configuration, seed and how the loop runs it.
pub type RunOptions = stage::runner::RunOptions<SurfaceConfig>;

/// What `metrics.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct SurfaceMetrics {
    pub heldout_psnr: f64,
    /// Held-out views the PSNR is computed on, each seen at `1/heldout_bin` of its size
    /// ([`render::heldout::plan`]).
    pub heldout_views: usize,
    pub heldout_bin: u32,
    pub iterations: usize,
    pub train_seconds: f64,
    pub rays_per_s: f64,
    pub with_prior: bool,
    /// Whether the background behind the box was learned (`background` in the config).
    pub learned_background: bool,
    /// The loss terms of the last step.
    pub final_terms: StepLog,
    pub mesh_vertices: usize,
    pub mesh_faces: usize,
}

fn io_err(path: &Path, e: std::io::Error) -> TrainError {
    TrainError::Invalid(format!("{}: {e}", path.display()))
}

impl stage::runner::Trainable for Trainer<'_> {
    type Log = StepLog;
    type Error = TrainError;

    fn step(&self) -> usize {
        self.step
    }

    fn train_step(&mut self) -> Result<stage::runner::StepReport<StepLog>, TrainError> {
        let rays_before = self.rays_done;
        let last = Trainer::train_step(self)?;
        // A rolled-back step's terms are not finite: the last good one is what is reported.
        if !last.rolled_back {
            self.last = last;
        }
        Ok(stage::runner::StepReport {
            log: last,
            rays: self.rays_done - rays_before,
            samples: 0,
            psnr: if last.rolled_back { f64::NAN } else { last.psnr as f64 },
            figures: vec![("loss", last.loss as f64), ("eik", last.eikonal as f64), ("s", last.s as f64)],
            notable: last.rolled_back,
        })
    }

    fn ledger(&self) -> engine::checkpoint::RunLedger {
        self.ledger
    }

    fn set_ledger(&mut self, ledger: engine::checkpoint::RunLedger) {
        self.ledger = ledger;
    }

    fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        Trainer::save_checkpoint(self, path)
    }

    fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        Trainer::load_checkpoint(self, path)
    }

    fn io_error(path: &Path, e: std::io::Error) -> TrainError {
        io_err(path, e)
    }
}

/// Trains (or resumes) the surface on `scene` with an optional prior and writes the run folder.
pub fn run(scene: &Scene, prior: Option<&prior::Prior>, opts: &RunOptions) -> Result<SurfaceMetrics, TrainError> {
    // The trainer checks the configuration, the scene and the prior first, so a refused run
    // leaves the output folder as it was (a finished run's config.toml is not overwritten).
    let setup = Instant::now();
    let mut trainer = Trainer::new(scene, opts.config.config.clone(), prior, opts.seed)?;
    if opts.config.config.sweep_points.weight > 0.0 && !opts.quiet {
        eprintln!(
            "surface: {} sweep points held on the zero level (plane sweep over {} training frames, {:.1} s)",
            trainer.sweep_point_count(),
            scene.train_indices().len(),
            setup.elapsed().as_secs_f64()
        );
    }
    if opts.config.config.lambda_manhattan > 0.0 && !opts.quiet {
        match trainer.manhattan_frame() {
            Some(f) => eprintln!(
                "surface: plain surfaces aligned with the room's frame read from the prior (axes {})",
                f.map(|a| format!("({:.3}, {:.3}, {:.3})", a.x, a.y, a.z)).join(", ")
            ),
            None => eprintln!("surface: the prior shows no room frame (no dominant planes): the Manhattan term is off"),
        }
    }
    stage::runner::train(&mut trainer, "surface", opts.config.config.iterations, opts)?;
    let train_seconds = trainer.ledger.train_seconds;
    let model = opts.out.join("model.safetensors");
    save_model(&trainer.field, &scene.normalization, &model)?;
    let plan = render::heldout::plan(scene, trainer.ledger.rays);
    let heldout_psnr = evaluate(scene, &trainer, &plan, opts)?;
    let m = trainer.mesh(opts.config.config.mesh_resolution, true).map_err(|e| TrainError::Invalid(e.to_string()))?;
    let mesh_path = opts.out.join("mesh.ply");
    geom::ply::write(&mesh_path, &m).map_err(|e| TrainError::Invalid(e.to_string()))?;
    let metrics = SurfaceMetrics {
        heldout_psnr,
        heldout_views: plan.frames.len(),
        heldout_bin: plan.bin,
        iterations: trainer.step,
        train_seconds,
        rays_per_s: trainer.ledger.rays as f64 / train_seconds.max(1e-9),
        with_prior: prior.is_some(),
        learned_background: trainer.field.environment.is_some(),
        final_terms: trainer.last,
        mesh_vertices: m.vertices.len(),
        mesh_faces: m.faces.len(),
    };
    let mpath = opts.out.join("metrics.json");
    let text = serde_json::to_string_pretty(&metrics).unwrap_or_default();
    geom::write_atomic(&mpath, text.as_bytes()).map_err(|e| io_err(&mpath, e))?;
    Ok(metrics)
}

/// Mean PSNR over the held-out views of `plan`; writes renders when asked.
fn evaluate(scene: &Scene, t: &Trainer, plan: &render::heldout::Plan, opts: &RunOptions) -> Result<f64, TrainError> {
    let renders = opts.out.join("renders");
    if opts.renders {
        geom::create_dir_all(&renders).map_err(|e| io_err(&renders, e))?;
    }
    let mut psnrs = Vec::new();
    let mut bar = opts.progress("held-out views", plan.frames.len(), 0, "views");
    for (done, &i) in plan.frames.iter().enumerate() {
        let fr = t.render_frame_at(i, plan.bin)?;
        psnrs.push(render::losses::image_psnr(&fr.color, &fr.target));
        if opts.renders {
            use data::image::Image8;
            let name = &scene.frames[i].name;
            for (suffix, img) in [
                ("rgb", Image8::from_unit(fr.width, fr.height, &fr.color)),
                ("depth", Image8::depth(fr.width, fr.height, &fr.depth)),
            ] {
                let p = renders.join(format!("{name}_{suffix}.png"));
                geom::write_atomic(&p, &img.to_png()).map_err(|e| io_err(&p, e))?;
            }
        }
        bar.update(done + 1, (done + 1) as f64, &[("PSNR", psnrs[done])]);
    }
    Ok(if psnrs.is_empty() { f64::NAN } else { psnrs.iter().sum::<f64>() / psnrs.len() as f64 })
}
