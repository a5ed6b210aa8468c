//! The prior's training on a tiny built-in scene: the loss falls, held-out PSNR beats the
//! first steps', and a run resumed from its checkpoint continues where it stopped.

use prior::config::{Preset, PriorConfig};
use prior::train::Trainer;
use render::BackgroundModel;

/// The built-in room with `views` views of `width` × `height`, frame 0 held out.
fn room(views: usize, width: u32, height: u32) -> data::Scene {
    let mut cfg = synth::SynthConfig::room();
    (cfg.views, cfg.width, cfg.height) = (views, width, height);
    let mut scene = synth::generate(&cfg).to_scene();
    scene.heldout = vec![0];
    scene
}

fn tiny_room() -> data::Scene {
    room(8, 40, 30)
}

fn tiny_config(iterations: usize) -> PriorConfig {
    let mut c = PriorConfig::preset(Preset::Indoor);
    c.iterations = iterations;
    c.batch_rays = 512;
    c.voxels_init = 32 * 32 * 32;
    c.voxels_final = 48 * 48 * 48;
    c.density_components = 4;
    c.appearance_components = 8;
    c.max_samples_per_ray = 128;
    // Masks once the tiny field has density (an empty field keeps the whole box).
    c.mask_update_at = vec![0.5, 0.75];
    // The tests of the other terms measure them alone; the free-space term has its own.
    c.free_space_weight = 0.0;
    c
}

/// A room seen sharply enough for the plane sweep to answer.
fn sweepable_room() -> data::Scene {
    room(24, 160, 120)
}

/// The tiny configuration with the indoor preset's free-space term and sweep, at 1024
/// rays a step.
fn sweep_config(iterations: usize) -> PriorConfig {
    let preset = PriorConfig::preset(Preset::Indoor);
    PriorConfig {
        free_space_weight: preset.free_space_weight,
        free_space_margin: preset.free_space_margin,
        free_space_min_ncc: preset.free_space_min_ncc,
        free_space_protect: preset.free_space_protect,
        batch_rays: 1024,
        ..tiny_config(iterations)
    }
}

/// Trains `c.iterations` steps on `scene` (seed 4); the step logs and the trainer.
fn train(scene: &data::Scene, c: PriorConfig) -> (Vec<prior::train::StepLog>, Trainer<'_>) {
    let mut t = Trainer::new(scene, c, 4).unwrap();
    let logs = (0..t.config.iterations).map(|_| t.train_step().unwrap()).collect();
    (logs, t)
}

/// [`train`], and the median depth error of frame 0 after it.
fn train_for_depth(scene: &data::Scene, c: PriorConfig) -> (Vec<prior::train::StepLog>, f64) {
    let (logs, t) = train(scene, c);
    (logs, median_depth_error(&t, scene))
}

/// Median |rendered − true depth| over the pixels of frame 0 the prior renders with a depth.
fn median_depth_error(t: &Trainer, scene: &data::Scene) -> f64 {
    depth_error_quantile(t, scene, 0.5)
}

/// The `q` quantile of |rendered − true depth| over the pixels of frame 0 the prior
/// renders with a depth.
fn depth_error_quantile(t: &Trainer, scene: &data::Scene, q: f64) -> f64 {
    let fr = t.render_frame(0).unwrap();
    let d = scene.depths[0].as_ref().unwrap();
    let w = scene.frames[0].intrinsics.width;
    let mut err: Vec<f64> = (0..fr.depth.len())
        .filter_map(|j| {
            let gt = d.get(j as u32 % w, j as u32 / w)?;
            (fr.depth[j] > 0.0).then(|| (fr.depth[j] as f64 - gt).abs())
        })
        .collect();
    err.sort_by(f64::total_cmp);
    err.get((q * err.len() as f64) as usize).copied().unwrap_or(f64::INFINITY)
}

/// The free-space term (the indoor preset's): nothing before `free_space_from`; after it,
/// on a room seen sharply enough for the plane sweep to answer, the sweep gives some of
/// the textured rays a cut at every step and the haze in front of the plain walls goes.
#[test]
fn free_space_up_to_the_stereo_depth_clears_the_haze() {
    let scene = sweepable_room();
    let preset = PriorConfig::preset(Preset::Indoor);
    assert_eq!(preset.free_space_weight, 1.0);
    let c = |w: f32| PriorConfig { free_space_weight: w, ..sweep_config(200) };
    let (logs, with) = train_for_depth(&scene, c(1.0));
    let from = c(1.0).step_at(c(1.0).free_space_from);
    assert!(logs[..from].iter().all(|l| l.stereo_rays == 0 && l.free_space == 0.0), "off before free_space_from");
    assert!(logs[from..].iter().all(|l| l.stereo_rays > 0), "cuts at every step after it");
    let (off, without) = train_for_depth(&scene, c(0.0));
    assert!(off.iter().all(|l| l.stereo_rays == 0));
    let cut = logs[from..].iter().map(|l| l.stereo_rays).sum::<usize>() / (logs.len() - from);
    println!(
        "median depth error {with:.3} m with the stereo cut ({cut} of 1024 rays cut per step), {without:.3} m without"
    );
    assert!(with < 0.8 * without, "the stereo-cut term clears the haze: {with} vs {without}");
    let mut bad = c(1.0);
    bad.free_space_min_ncc = 1.5;
    assert!(bad.validate().unwrap_err().contains("free_space_min_ncc"));
    bad.free_space_min_ncc = 0.7;
    bad.free_space_weight = -1.0;
    assert!(bad.validate().unwrap_err().contains("free_space_weight"));
    bad.free_space_weight = 1.0;
    bad.free_space_from = 1.5;
    assert!(bad.validate().unwrap_err().contains("free_space_from"));
    bad.free_space_from = 0.1;
    bad.random_background_from = -0.5;
    assert!(bad.validate().unwrap_err().contains("random_background_from"));
}

/// The cells the carving spares: none before `free_space_from`, then more as the sweep
/// answers, none when the key is 0, and the same after a checkpoint round trip.
#[test]
fn the_carving_spares_the_sweeps_points_and_a_resumed_run_keeps_them() {
    let scene = sweepable_room();
    let c = sweep_config(40);
    assert!(c.free_space_protect > 0.0, "on in the indoor preset");
    let mut t = Trainer::new(&scene, c.clone(), 4).unwrap();
    let from = c.step_at(c.free_space_from);
    let mut shares = Vec::new();
    while t.step < c.iterations {
        t.train_step().unwrap();
        shares.push(t.protected_share().unwrap());
    }
    assert!(shares[..from].iter().all(|s| *s == 0.0), "nothing spared before the carving starts");
    let last = shares[shares.len() - 1];
    assert!(last > shares[from] && last < 0.5, "the spared cells grow and stay a part of the box: {shares:?}");
    let dir = std::env::temp_dir().join(format!("np-protected-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("checkpoint.safetensors");
    t.save_checkpoint(&path).unwrap();
    let mut resumed = Trainer::new(&scene, c.clone(), 4).unwrap();
    assert_eq!(resumed.protected_share(), Some(0.0));
    resumed.load_checkpoint(&path).unwrap();
    assert_eq!(resumed.protected_share(), Some(last));
    std::fs::remove_dir_all(&dir).ok();
    let off = Trainer::new(&scene, PriorConfig { free_space_protect: 0.0, ..c }, 4).unwrap();
    assert_eq!(off.protected_share(), None);
    let mut bad = sweep_config(40);
    bad.free_space_protect = -0.1;
    assert!(bad.validate().unwrap_err().contains("free_space_protect"));
}

#[test]
fn training_lowers_the_loss() {
    let scene = tiny_room();
    let mut t = Trainer::new(&scene, tiny_config(120), 1).unwrap();
    let first: Vec<f32> = (0..5).map(|_| t.train_step().unwrap().psnr).collect();
    let mut last = Vec::new();
    while t.step < 120 {
        let l = t.train_step().unwrap();
        if t.step > 110 {
            last.push(l.psnr);
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    assert!(mean(&last) > mean(&first) + 6.0, "PSNR {:.2} → {:.2}", mean(&first), mean(&last));
    assert!(t.occupancy.is_some(), "the mask was updated");
    let fr = t.render_frame(0).unwrap();
    assert_eq!(fr.color.len(), 40 * 30 * 3);
    let mean_opacity = fr.opacity.iter().sum::<f32>() / fr.opacity.len() as f32;
    let with_depth = fr.depth.iter().filter(|d| **d > 0.0).count();
    assert!(mean_opacity > 0.3 && with_depth > 0, "opacity {mean_opacity}, {with_depth} pixels with depth");
}

#[test]
fn resume_continues_where_it_stopped() {
    let scene = tiny_room();
    let cfg = tiny_config(40);
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("checkpoint.safetensors");
    let mut a = Trainer::new(&scene, cfg.clone(), 2).unwrap();
    for _ in 0..25 {
        a.train_step().unwrap();
    }
    a.save_checkpoint(&ckpt).unwrap();
    let cont: Vec<f32> = (0..5).map(|_| a.train_step().unwrap().loss).collect();
    let mut b = Trainer::new(&scene, cfg.clone(), 99).unwrap();
    b.load_checkpoint(&ckpt).unwrap();
    assert_eq!(b.step, 25);
    let resumed: Vec<f32> = (0..5).map(|_| b.train_step().unwrap().loss).collect();
    for (x, y) in cont.iter().zip(&resumed) {
        // Parallel reductions may sum in another order: equal up to rounding.
        assert!((x - y).abs() <= 1e-3 * x.abs().max(1e-6), "{cont:?} vs {resumed:?}");
    }
    // A checkpoint of another configuration is refused with a message naming it.
    let mut other = cfg.clone();
    other.lr_grid *= 2.0;
    let mut c = Trainer::new(&scene, other, 0).unwrap();
    let e = c.load_checkpoint(&ckpt).expect_err("different configuration").to_string();
    assert!(e.contains("checkpoint.safetensors") && e.contains("different configuration"), "{e}");
    // So is one made on other data (here the held-out split differs).
    let mut moved = scene.clone();
    moved.heldout = vec![1];
    let mut d = Trainer::new(&moved, cfg.clone(), 0).unwrap();
    let e = d.load_checkpoint(&ckpt).expect_err("another scene").to_string();
    assert!(e.contains("checkpoint.safetensors") && e.contains("another scene"), "{e}");
    // The run's figures travel with the checkpoint.
    a.ledger = engine::checkpoint::RunLedger { train_seconds: 12.5, rays: 4096, samples: 99_000, psnr: 21.25 };
    a.save_checkpoint(&ckpt).unwrap();
    let mut e2 = Trainer::new(&scene, cfg.clone(), 0).unwrap();
    e2.load_checkpoint(&ckpt).unwrap();
    assert_eq!(e2.ledger, a.ledger);
    // `auto` is `random` in a room: a checkpoint made under one continues under the other.
    for (made, now) in
        [(BackgroundModel::Auto, BackgroundModel::Random), (BackgroundModel::Random, BackgroundModel::Auto)]
    {
        let mut c = cfg.clone();
        c.background = made;
        Trainer::new(&scene, c.clone(), 0).unwrap().save_checkpoint(&ckpt).unwrap();
        c.background = now;
        Trainer::new(&scene, c, 0).unwrap().load_checkpoint(&ckpt).unwrap();
    }
    // Where `auto` learns it (an object seen from outside, no alpha), it is `learned`, not
    // `fixed`; and a field without a learned background is refused by a run that learns one.
    let mut sc = synth::SynthConfig::object();
    (sc.views, sc.width, sc.height) = (3, 16, 12);
    let object = synth::generate(&sc).to_scene();
    let with = |b: BackgroundModel| PriorConfig { background: b, ..cfg.clone() };
    assert!(with(BackgroundModel::Auto).same_run_as(&with(BackgroundModel::Learned), &object));
    assert!(!with(BackgroundModel::Auto).same_run_as(&with(BackgroundModel::Fixed), &object));
    assert!(with(BackgroundModel::Auto).same_run_as(&with(BackgroundModel::Random), &scene));
    assert!(!with(BackgroundModel::Auto).same_run_as(&with(BackgroundModel::Fixed), &scene));
    assert!(!with(BackgroundModel::Random).same_run_as(&with(BackgroundModel::Fixed), &scene));
    let fixed = Trainer::new(&object, with(BackgroundModel::Fixed), 0).unwrap();
    fixed.save_checkpoint(&ckpt).unwrap();
    let mut learning = Trainer::new(&object, with(BackgroundModel::Learned), 0).unwrap();
    let e = learning.load_checkpoint(&ckpt).expect_err("fixed against learned").to_string();
    assert!(e.contains("different configuration"), "{e}");
    // A checkpoint from before the key existed reads as the default, `auto`, which learns
    // here; its field has no learned background, so it is refused rather than continued
    // with the fixed colour under a configuration saying otherwise.
    let mut t = engine::checkpoint::Tensors::load(&ckpt).unwrap();
    let old: String =
        t.metadata["config"].lines().filter(|l| !l.starts_with("background =")).map(|l| l.to_string() + "\n").collect();
    t.metadata.insert("config".into(), old);
    t.save(&ckpt).unwrap();
    let mut auto = Trainer::new(&object, with(BackgroundModel::Auto), 0).unwrap();
    let e = auto.load_checkpoint(&ckpt).expect_err("no environment in the checkpoint").to_string();
    assert!(e.contains("has no learned background"), "{e}");
}

/// Depth supervision (`depth_weight`) on a scene with metric depth: the term covers every
/// ray, falls, and the rendered depth ends closer to the truth than without it.
#[test]
fn depth_supervision_pins_the_depth() {
    let scene = tiny_room();
    let run = |w: f32| train_for_depth(&scene, PriorConfig { depth_weight: w, ..tiny_config(150) });
    let (logs, with) = run(2.0);
    assert!(logs.iter().all(|l| l.depth_rays == 512), "every ray of the room has a depth");
    let mean = |r: std::ops::Range<usize>| logs[r].iter().map(|l| l.depth).sum::<f32>() / 10.0;
    let (a, b) = (mean(0..10), mean(140..150));
    let (_, without) = run(0.0);
    println!("depth term {a:.4} → {b:.4}; median depth error {with:.3} m with, {without:.3} m without");
    assert!(b < 0.5 * a, "the depth term falls: {a} → {b}");
    assert!(with < 0.5 * without, "depth supervision pins the depth: {with} vs {without}");
}

/// The object scene at 40 × 30 pixels, 8 views: its sky pixels have no depth.
fn small_object_scene() -> data::Scene {
    let mut sc = synth::SynthConfig::object();
    sc.views = 8;
    sc.width = 40;
    sc.height = 30;
    synth::generate(&sc).to_scene()
}

/// A 200-step prior on `scene` (40 pixels wide) against the background `bg`: whether it
/// learned one, and over every frame's sky pixels (no depth) the mean colour error, the
/// mean opacity and their count.
fn sky_after_training(scene: &data::Scene, bg: render::BackgroundModel) -> (bool, f64, f64, usize) {
    let mut c = tiny_config(200);
    c.background = bg;
    let mut t = Trainer::new(scene, c, 5).unwrap();
    while t.step < 200 {
        t.train_step().unwrap();
    }
    let (mut err, mut opacity, mut n) = (0.0f64, 0.0f64, 0usize);
    for f in 0..scene.frames.len() {
        let fr = t.render_frame(f).unwrap();
        let d = scene.depths[f].as_ref().unwrap();
        for j in 0..fr.opacity.len() {
            if d.get((j % 40) as u32, (j / 40) as u32).is_none() {
                err += (0..3).map(|k| (fr.color[3 * j + k] - fr.target[3 * j + k]).abs() as f64).sum::<f64>() / 3.0;
                opacity += fr.opacity[j] as f64;
                n += 1;
            }
        }
    }
    (t.field.environment.is_some(), err / n.max(1) as f64, opacity / n.max(1) as f64, n)
}

/// The object scene's images have no alpha channel and show a sky behind the ground: with
/// the learned background (`auto` there) the sky's pixels are rendered closer to its colour
/// and their rays leave the box emptier than against the fixed white background, which the
/// field can only tint with a haze.
#[test]
fn learned_background_takes_the_sky() {
    let scene = small_object_scene();
    assert!(!scene.images_have_alpha && scene.kind == data::SceneKind::Object);
    let run = |bg| sky_after_training(&scene, bg);
    let (learned, err_l, op_l, n) = run(render::BackgroundModel::Auto);
    let (fixed, err_f, op_f, _) = run(render::BackgroundModel::Fixed);
    println!("{n} sky pixels: learned error {err_l:.4}, opacity {op_l:.3}; fixed error {err_f:.4}, opacity {op_f:.3}");
    assert!(learned && !fixed, "auto learns the background here, fixed does not");
    assert!(n >= 50, "the views see the sky ({n} pixels)");
    assert!(err_l < 0.5 * err_f, "the sky is rendered closer to its colour: error {err_l} vs {err_f}");
    assert!(op_l < 0.5 * op_f, "sky rays leave the box emptier: opacity {op_l} vs {op_f}");
}

/// A random background leaves a ray that escapes the box no colour to match, so in a room
/// the field stops every ray inside the box: the tiny room's pixels come out opaque, at
/// least as much as against the fixed white background. At the tiny configuration's rates
/// random colours from the first step hold the empty field empty (under 10 dB after 200
/// steps); drawn from `random_background_from` on, after the fixed colour, they do not.
#[test]
fn random_background_stops_every_ray_in_the_box() {
    let scene = tiny_room();
    let mean_opacity = |bg: render::BackgroundModel| {
        let mut c = tiny_config(200);
        c.background = bg;
        let mut t = Trainer::new(&scene, c, 5).unwrap();
        while t.step < 200 {
            t.train_step().unwrap();
        }
        let (mut opacity, mut n) = (0.0f64, 0usize);
        for f in scene.train_indices() {
            let fr = t.render_frame(f).unwrap();
            opacity += fr.opacity.iter().map(|&o| o as f64).sum::<f64>();
            n += fr.opacity.len();
        }
        opacity / n.max(1) as f64
    };
    let (random, fixed) = (mean_opacity(BackgroundModel::Random), mean_opacity(BackgroundModel::Fixed));
    println!("mean opacity of the room's training pixels: random {random:.4}, fixed {fixed:.4}");
    assert!(random > 0.95, "every ray stops in the box against a random background: {random}");
    assert!(random >= fixed - 0.01, "at least as opaque as against the fixed one: {random} vs {fixed}");
}
