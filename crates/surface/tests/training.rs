//! The surface stage on a tiny built-in room with a briefly trained prior: every loss term
//! falls, a resumed run continues exactly, a broken step rolls back, and the mesh closes.

use surface::{Preset, SurfaceConfig, Trainer};

fn tiny_room() -> data::Scene {
    let mut cfg = synth::SynthConfig::room();
    cfg.views = 10;
    cfg.width = 48;
    cfg.height = 36;
    let mut scene = synth::generate(&cfg).to_scene();
    scene.heldout = vec![0];
    scene
}

fn tiny_prior(scene: &data::Scene) -> prior::Prior {
    let mut c = prior::config::PriorConfig::preset(prior::config::Preset::Indoor);
    c.iterations = 200;
    c.batch_rays = 512;
    c.density_components = 4;
    c.appearance_components = 8;
    c.max_samples_per_ray = 128;
    // The faint, hazy prior these tests are sized for (its walls reach alpha ~0.05), whatever
    // the preset says of the free-space term, which carves it into a sharp one in 200 steps,
    // and of the background, whose random colours close it into an opaque one.
    c.free_space_weight = 0.0;
    c.background = render::BackgroundModel::Fixed;
    let mut t = prior::train::Trainer::new(scene, c, 3).unwrap();
    while t.step < 200 {
        t.train_step().unwrap();
    }
    t.prior()
}

fn tiny_config(iterations: usize) -> SurfaceConfig {
    let mut c = SurfaceConfig::preset(Preset::Indoor);
    c.iterations = iterations;
    c.batch_rays = 256;
    c.sections = 32;
    c.mesh_resolution = 48;
    c
}

#[test]
fn training_lowers_every_loss_term() {
    let scene = tiny_room();
    let prior = tiny_prior(&scene);
    let mut cfg = tiny_config(150);
    // Hold the prior weights for the measurement (the preset decays them to 1 %).
    cfg.prior_final_factor = 1.0;
    // A learned s only: the preset's rising floor on s sharpens the SDF's alphas on purpose,
    // and the L1 distance to the prior's soft alphas then grows with it.
    cfg.s_floor_final = 0.0;
    // The 200-step prior is faint (its walls reach alpha ~0.05 at its step): call a sample
    // occupied from alpha 0.01 so that L_c has samples to act on.
    cfg.sigma_occupied_alpha = 0.01;
    // The curvature term rides along, held to the end (it need not fall: it is measured
    // where surfaces form).
    cfg.lambda_curvature = 1e-3;
    cfg.curvature_until = 0.0;
    let mut t = Trainer::new(&scene, cfg, Some(&prior), 1).unwrap();
    let logs: Vec<surface::StepLog> = (0..150).map(|_| t.train_step().unwrap()).collect();
    assert!(logs[140..].iter().all(|l| l.curvature > 0.0 && l.curvature.is_finite()), "curvature measured");
    let mean = |r: std::ops::Range<usize>, f: fn(&surface::StepLog) -> f32| {
        let n = r.len() as f32;
        logs[r].iter().map(f).sum::<f32>() / n
    };
    for (name, f) in [
        ("rgb", (|l: &surface::StepLog| l.rgb) as fn(&surface::StepLog) -> f32),
        ("sigma", |l| l.sigma),
        ("color", |l| l.color),
        ("total", |l| l.loss),
    ] {
        let (a, b) = (mean(0..10, f), mean(140..150, f));
        println!("{name}: {a:.4} → {b:.4}");
        assert!(a > 0.0, "{name} is zero from the start: nothing to measure");
        assert!(b < a, "{name} did not fall: {a} → {b}");
    }
    let (e0, e1) = (mean(0..10, |l| l.eikonal), mean(140..150, |l| l.eikonal));
    println!("eikonal: {e0:.4} → {e1:.4}");
    assert!(e1 < e0 && e1 < 0.1, "the eikonal term falls and keeps |∇f| near 1: {e0} → {e1}");
    assert!(logs.iter().all(|l| !l.rolled_back));
    let m = t.mesh(48, true).unwrap();
    assert!(m.faces.len() > 100, "a surface was extracted");
    assert_eq!(m.colors.as_ref().map(|c| c.len()), Some(m.vertices.len()));
    // Vertices are in the world frame: inside the room's box (5 × 4 × 2.6 m) with margin.
    let b = m.bounds();
    assert!(b.min.x > -0.5 && b.max.x < 5.5 && b.max.z < 3.2, "{b:?}");
}

#[test]
fn resume_continues_exactly() {
    let scene = tiny_room();
    let cfg = tiny_config(20);
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("checkpoint.safetensors");
    let mut a = Trainer::new(&scene, cfg.clone(), None, 2).unwrap();
    for _ in 0..10 {
        a.train_step().unwrap();
    }
    a.save_checkpoint(&ckpt).unwrap();
    for _ in 0..10 {
        a.train_step().unwrap();
    }
    let mut b = Trainer::new(&scene, cfg, None, 2).unwrap();
    b.load_checkpoint(&ckpt).unwrap();
    assert_eq!(b.step, 10);
    for _ in 0..10 {
        b.train_step().unwrap();
    }
    assert_eq!(a.field.encoder.params(), b.field.encoder.params());
    assert_eq!(a.field.sdf_mlp.params, b.field.sdf_mlp.params);
    assert_eq!(a.field.log_s, b.field.log_s);
    // A checkpoint is refused for another configuration, other data or a prior it was not
    // made with, each named; the run's figures and last terms travel with it.
    let refused = |t: &mut Trainer, what: &str| {
        let e = t.load_checkpoint(&ckpt).expect_err(what).to_string();
        assert!(e.contains("checkpoint.safetensors") && e.contains(what), "{e}");
    };
    let mut other = tiny_config(20);
    other.lr_grid *= 2.0;
    refused(&mut Trainer::new(&scene, other, None, 2).unwrap(), "a different configuration");
    let mut moved = scene.clone();
    moved.heldout = vec![1];
    refused(&mut Trainer::new(&moved, tiny_config(20), None, 2).unwrap(), "another scene");
    let prior = tiny_prior(&scene);
    refused(&mut Trainer::new(&scene, tiny_config(20), Some(&prior), 2).unwrap(), "no prior");
    a.ledger = engine::checkpoint::RunLedger { train_seconds: 3.5, rays: 2048, samples: 0, psnr: 18.5 };
    a.last = surface::StepLog { step: 7, loss: 0.5, psnr: 18.5, ..Default::default() };
    a.save_checkpoint(&ckpt).unwrap();
    let mut c = Trainer::new(&scene, tiny_config(20), None, 2).unwrap();
    c.load_checkpoint(&ckpt).unwrap();
    assert_eq!(c.ledger, a.ledger);
    assert_eq!((c.last.step, c.last.loss), (a.last.step, a.last.loss));
}

#[test]
fn a_non_finite_step_is_rolled_back() {
    let scene = tiny_room();
    let mut t = Trainer::new(&scene, tiny_config(10), None, 4).unwrap();
    t.train_step().unwrap();
    t.field.sdf_mlp.params[0] = f32::NAN;
    let l = t.train_step().unwrap();
    assert!(l.rolled_back);
    assert!(t.lr_scale < 1.0);
    // The last good state (here the initial one) is back, and training goes on.
    assert!(t.field.sdf_mlp.params.iter().all(|v| v.is_finite()));
    let l = t.train_step().unwrap();
    assert!(!l.rolled_back && l.loss.is_finite());
}

#[test]
fn multiview_rays_and_depth_patches_join_the_batch_once_a_surface_exists() {
    let scene = tiny_room();
    let prior = tiny_prior(&scene);
    let mut cfg = tiny_config(60);
    cfg.multiview.enabled = true;
    cfg.multiview.from = 0.5;
    cfg.multiview.rays = 64;
    // A generous threshold: this faint prior and a 30-step surface are far from exact.
    cfg.multiview.t0 = 0.2;
    use surface::config::VisibilityMethod;
    for method in
        [VisibilityMethod::Projection, VisibilityMethod::PriorNormalized, VisibilityMethod::PriorTransmittance]
    {
        cfg.multiview.visibility = method;
        // Depth consistency alongside, in the first run (the prior's density varies a lot
        // after 200 steps, so sgn_σ is relaxed).
        cfg.depth.enabled = method == VisibilityMethod::Projection;
        cfg.depth.from = 0.5;
        cfg.depth.t2 = 1e3;
        let mut t = Trainer::new(&scene, cfg.clone(), Some(&prior), 5).unwrap();
        let logs: Vec<surface::StepLog> = (0..60).map(|_| t.train_step().unwrap()).collect();
        assert!(logs[..30].iter().all(|l| l.multiview_candidates == 0), "{method:?}: off before `from`");
        let cand: usize = logs[30..].iter().map(|l| l.multiview_candidates).sum();
        let added: usize = logs[30..].iter().map(|l| l.multiview_rays).sum();
        println!("{method:?}: {cand} projections checked, {added} rays added");
        // The inverted sphere has shrunk onto the walls by then: most reference rays cross it
        // and project into a neighbour view.
        assert!(cand > 30 * 64 / 4, "{method:?}: {cand} candidates");
        assert!(added > 0 && added <= cand, "{method:?}: some, not all, pass the check");
        assert!(logs.iter().all(|l| l.loss.is_finite() && !l.rolled_back));
        let patches: usize = logs.iter().map(|l| l.depth_patches).sum();
        if cfg.depth.enabled {
            println!("depth: {patches} patches counted, last term {:.2e}", logs[59].depth);
            assert!(logs[..30].iter().all(|l| l.depth_patches == 0));
            assert!(patches > 30, "flat patches on walls and floor count: {patches}");
            assert!(logs.iter().all(|l| l.depth.is_finite() && l.depth >= 0.0));
        } else {
            assert_eq!(patches, 0);
        }
    }
}

/// `+depth`: with the scene's metric depth as supervision the depth term counts every ray
/// (the synthetic room has depth everywhere) and falls; without depth maps it counts none.
#[test]
fn sensor_depth_supervision_falls() {
    let mut scene = tiny_room();
    let mut cfg = tiny_config(100);
    cfg.sensor_depth.enabled = true;
    cfg.sensor_depth.weight = 1.0;
    let mut t = Trainer::new(&scene, cfg.clone(), None, 1).unwrap();
    let logs: Vec<surface::StepLog> = (0..100).map(|_| t.train_step().unwrap()).collect();
    assert!(logs.iter().all(|l| l.sensor_depth_rays == cfg.batch_rays), "every ray has a depth");
    let mean = |r: std::ops::Range<usize>| logs[r].iter().map(|l| l.sensor_depth).sum::<f32>() / 10.0;
    let (a, b) = (mean(0..10), mean(90..100));
    println!("sensor depth: {a:.4} → {b:.4}");
    assert!(a > 0.05 && b < 0.5 * a, "the depth term falls: {a} → {b}");
    for d in &mut scene.depths {
        *d = None;
    }
    let mut t = Trainer::new(&scene, cfg, None, 1).unwrap();
    let l = t.train_step().unwrap();
    assert_eq!((l.sensor_depth_rays, l.sensor_depth), (0, 0.0));
}

/// A room's inverted initial sphere holds every camera (a camera outside it would start
/// inside the solid, behind a surface NeuS renders transparent from there).
#[test]
fn the_inverted_sphere_holds_every_camera() {
    let mut scene = tiny_room();
    let t = Trainer::new(&scene, tiny_config(10), None, 1).unwrap();
    assert_eq!(t.field.config.init_radius, tiny_config(10).init_radius, "cameras well inside keep the preset");
    // Twice the scale puts the cameras near the faces of the normalised box.
    scene.normalization.scale *= 2.0;
    let cams: Vec<f32> = scene
        .frames
        .iter()
        .flat_map(|f| scene.normalization.to_normalized(f.pose.center()).to_array().map(|v| v as f32))
        .collect();
    let farthest = cams.chunks(3).map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()).fold(0.0f32, f32::max);
    assert!(farthest > 0.9, "the test needs cameras outside the preset's sphere: {farthest}");
    let t = Trainer::new(&scene, tiny_config(10), None, 1).unwrap();
    assert!(t.field.config.init_radius >= 1.2 * farthest + 0.099, "{} vs {farthest}", t.field.config.init_radius);
    let mut f = vec![0.0f32; cams.len() / 3];
    t.field.sdf(&cams, &mut f);
    assert!(f.iter().all(|v| *v > 0.0), "every camera starts in free space: {f:?}");
}

/// The free-space hinge pulls cameras that start inside the solid out of it: a plain
/// (not inverted) sphere around the room's cameras puts them all inside; with the term
/// on, their SDF rises to about the margin within a few dozen steps.
#[test]
fn camera_free_space_moves_cameras_out_of_the_solid() {
    let scene = tiny_room();
    let mut cfg = tiny_config(60);
    cfg.inverted = false;
    cfg.init_radius = 0.9;
    cfg.camera_free_space = 1.0;
    let mut t = Trainer::new(&scene, cfg, None, 1).unwrap();
    let logs: Vec<surface::StepLog> = (0..60).map(|_| t.train_step().unwrap()).collect();
    let (a, b) = (logs[0].camera_free_space, logs[59].camera_free_space);
    println!("camera hinge: {a:.4} → {b:.4}");
    assert!(a > 0.1 && b < 0.1 * a, "{a} → {b}");
    let cams: Vec<f32> = scene
        .frames
        .iter()
        .flat_map(|f| scene.normalization.to_normalized(f.pose.center()).to_array().map(|v| v as f32))
        .collect();
    let mut f = vec![0.0f32; cams.len() / 3];
    t.field.sdf(&cams, &mut f);
    // From about −0.45 (0.9 − ‖c‖) to around the margin.
    let mean = f.iter().sum::<f32>() / f.len() as f32;
    assert!(mean > 0.0, "mean SDF at the cameras {mean} ({f:?})");
}

/// `+mono` on cues known only up to a per-image scale and shift: the room's depth maps
/// remapped by a different affine map in every frame and marked relative, and its normals.
/// Both terms fall; a scene without cues is refused by name.
#[test]
fn mono_cues_supervise_the_surface() {
    let mut scene = tiny_room();
    for (i, d) in scene.depths.iter_mut().enumerate() {
        let d = d.as_mut().expect("the built-in room has depth");
        d.kind = data::DepthKind::Relative;
        d.world_per_unit *= 0.3 + 0.1 * i as f64;
        let shift = 500 + 97 * i as u16;
        for v in d.data.iter_mut().filter(|v| **v > 0) {
            *v = (*v / 2).saturating_add(shift);
        }
    }
    assert!(scene.normals.iter().all(|n| n.is_some()), "the built-in room has normals");
    let mut cfg = tiny_config(120);
    cfg.mono.enabled = true;
    cfg.mono.depth_weight = 1.0;
    cfg.mono.normal_weight = 0.1;
    let mut t = Trainer::new(&scene, cfg.clone(), None, 1).unwrap();
    let logs: Vec<surface::StepLog> = (0..120).map(|_| t.train_step().unwrap()).collect();
    assert!(logs.iter().all(|l| l.mono_rays == cfg.mono.groups * cfg.mono.rays_per_group && !l.rolled_back));
    let mean = |r: std::ops::Range<usize>, f: fn(&surface::StepLog) -> f32| logs[r].iter().map(f).sum::<f32>() / 15.0;
    let (d0, d1) = (mean(0..15, |l| l.mono_depth), mean(105..120, |l| l.mono_depth));
    let (n0, n1) = (mean(0..15, |l| l.mono_normal), mean(105..120, |l| l.mono_normal));
    println!("mono depth: {d0:.5} → {d1:.5}; mono normal: {n0:.4} → {n1:.4}");
    assert!(d0 > 0.0 && d1 < 0.5 * d0, "the scale-and-shift invariant depth loss falls: {d0} → {d1}");
    assert!(n0 > 0.0 && n1 < 0.7 * n0, "the normal loss falls: {n0} → {n1}");
    for (d, n) in scene.depths.iter_mut().zip(scene.normals.iter_mut()) {
        *d = None;
        *n = None;
    }
    let err = Trainer::new(&scene, cfg, None, 1).err().expect("no cues: refused").to_string();
    assert!(err.contains("mono") && err.contains("normal"), "{err}");
}

/// The object scene's images have no alpha channel and show a sky: with `auto` the surface
/// learns the background, starting from the prior's when it has one of the same degree,
/// and renders the sky's pixels closer to their colour than against the fixed white, while
/// a room (seen from inside) keeps the fixed colour.
#[test]
fn learned_background_starts_from_the_prior_and_takes_the_sky() {
    let mut sc = synth::SynthConfig::object();
    sc.views = 8;
    sc.width = 40;
    sc.height = 30;
    let scene = synth::generate(&sc).to_scene();
    let mut cfg = SurfaceConfig::preset(Preset::Object);
    cfg.iterations = 120;
    cfg.batch_rays = 256;
    cfg.sections = 32;
    cfg.mesh_resolution = 48;
    // A prior whose learned background is a known colour (no training needed for this).
    let fc = prior::FieldConfig {
        resolution: [8, 8, 8],
        density_components: 2,
        appearance_components: 2,
        environment_degree: Some(cfg.background_degree),
        ..Default::default()
    };
    let b = scene.normalization.box_to_normalized(&scene.bounds);
    let mut field = prior::RadianceField::new(fc, b, 1);
    field.environment = Some(render::Environment::uniform(cfg.background_degree, [0.8, 0.8, 0.85]));
    let p = prior::Prior::new(field, 0.01, scene.normalization);
    // The default keeps the fixed colour; `auto` learns it here, starting from the prior's.
    assert!(Trainer::new(&scene, cfg.clone(), Some(&p), 1).unwrap().field.environment.is_none());
    cfg.background = render::BackgroundModel::Auto;
    let t = Trainer::new(&scene, cfg.clone(), Some(&p), 1).unwrap();
    assert_eq!(t.field.environment, p.field.environment, "started from the prior's background");
    let mut room = tiny_config(10);
    room.background = render::BackgroundModel::Auto;
    assert!(Trainer::new(&tiny_room(), room, None, 1).unwrap().field.environment.is_none(), "a room keeps it fixed");
    let sky_error = |bg: render::BackgroundModel| {
        let mut c = cfg.clone();
        c.background = bg;
        let mut t = Trainer::new(&scene, c, None, 3).unwrap();
        while t.step < 120 {
            t.train_step().unwrap();
        }
        let (mut err, mut n) = (0.0f64, 0usize);
        for f in 0..scene.frames.len() {
            let fr = t.render_frame(f).unwrap();
            let d = scene.depths[f].as_ref().unwrap();
            for j in (0..fr.opacity.len()).filter(|&j| d.get((j % 40) as u32, (j / 40) as u32).is_none()) {
                err += (0..3).map(|k| (fr.color[3 * j + k] - fr.target[3 * j + k]).abs() as f64).sum::<f64>() / 3.0;
                n += 1;
            }
        }
        (t.field.environment.is_some(), err / n.max(1) as f64)
    };
    let ((learned, e_l), (fixed, e_f)) =
        (sky_error(render::BackgroundModel::Auto), sky_error(render::BackgroundModel::Fixed));
    println!("sky pixels' error: learned {e_l:.4}, fixed {e_f:.4}");
    assert!(learned && !fixed);
    assert!(e_l < 0.7 * e_f, "the sky is rendered closer to its colour: {e_l} vs {e_f}");
}

#[test]
fn a_model_file_with_a_frame_that_cannot_be_is_refused_naming_it() {
    let field = surface::SdfField::new(surface::FieldConfig::default(), [-1.0; 3], [1.0; 3], 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    surface::save_model(&field, &geom::Normalization { center: glam::DVec3::ZERO, scale: 0.5 }, &path).unwrap();
    assert!(surface::load_model(&path).is_ok());
    for value in [
        r#"{"center":[0.0,0.0,0.0],"scale":0.0}"#,
        r#"{"center":[0.0,0.0,0.0],"scale":-1.0}"#,
        r#"{"center":[null,0.0,0.0],"scale":1.0}"#,
        r#"{"center":[1e309,0.0,0.0],"scale":1.0}"#,
    ] {
        let mut t = engine::checkpoint::Tensors::load(&path).unwrap();
        t.metadata.insert("normalization".into(), value.into());
        let bad = dir.path().join("bad.safetensors");
        t.save(&bad).unwrap();
        let e = surface::load_model(&bad).err().unwrap_or_else(|| panic!("{value} was accepted")).to_string();
        assert!(e.contains("bad.safetensors") && e.contains("normali"), "{value}: {e}");
    }
}
