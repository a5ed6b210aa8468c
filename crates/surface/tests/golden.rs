//! Golden test: a fixed seed gives the same trained state, so a change that is meant to
//! preserve behaviour (a refactor, a crate swap) can be checked to do so.
//!
//! A tiny built-in room trains a prior for a few steps with its preset's terms (free space
//! by the plane sweep, depth supervision), then a surface for a few steps with every
//! optional term switched on from the first step (multi-view rays, depth consistency, sensor depth, `+mono`, the sweep points, curvature, camera
//! free space, prior-guided fine points; the Manhattan term is on by default but idle, as
//! the few-step prior shows no room frame). Each checkpoint tensor is reduced to its sum,
//! sum of squares and a few samples, compared with the recorded values at a relative
//! tolerance of 1e-4 (the same machine reproduces them bit for bit; another CPU's vector
//! width may change the rounding of the reductions). `GOLDEN_PRINT=1` prints the current
//! values in the test's own syntax, to record them after an intended change.

use engine::checkpoint::Tensors;
use std::collections::BTreeMap;

fn tiny_room() -> data::Scene {
    let mut cfg = synth::SynthConfig::room();
    cfg.views = 16;
    cfg.width = 40;
    cfg.height = 30;
    let mut scene = synth::generate(&cfg).to_scene();
    scene.heldout = vec![0];
    scene
}

/// (sum, sum of squares, the values at eight fixed positions) of each tensor.
fn fingerprint(t: &Tensors) -> BTreeMap<String, (f64, f64, Vec<f32>)> {
    t.tensors
        .iter()
        .map(|(name, v)| {
            let sum: f64 = v.data.iter().map(|&x| x as f64).sum();
            let sq: f64 = v.data.iter().map(|&x| (x as f64) * (x as f64)).sum();
            let n = v.data.len();
            let picks = (0..8).map(|k| if n == 0 { 0.0 } else { v.data[(k * 7919 + 13) % n] }).collect();
            (name.clone(), (sum, sq, picks))
        })
        .collect()
}

fn check(what: &str, got: &BTreeMap<String, (f64, f64, Vec<f32>)>, want: &[(&str, f64, f64, [f32; 8])]) {
    if std::env::var_os("GOLDEN_PRINT").is_some() {
        println!("const {}: &[(&str, f64, f64, [f32; 8])] = &[", what.to_uppercase());
        for (name, (s, q, p)) in got {
            let p: Vec<String> = p.iter().map(|v| format!("{v:e}")).collect();
            println!("    (\"{name}\", {s:e}, {q:e}, [{}]),", p.join(", "));
        }
        println!("];");
        return;
    }
    let names: Vec<&str> = got.keys().map(|k| k.as_str()).collect();
    let expected: Vec<&str> = want.iter().map(|w| w.0).collect();
    assert_eq!(names, expected, "{what}: the checkpoint's tensors");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * a.abs().max(b.abs()) + 1e-9;
    let mut exact = true;
    for (name, s, q, p) in want {
        let (gs, gq, gp) = &got[*name];
        assert!(close(*gs, *s) && close(*gq, *q), "{what} {name}: sum {gs:e} / {s:e}, squares {gq:e} / {q:e}");
        for (a, b) in gp.iter().zip(p) {
            assert!(close(*a as f64, *b as f64), "{what} {name}: sample {a:e} / {b:e}");
        }
        exact &= gs == s && gq == q && gp.iter().zip(p).all(|(a, b)| a == b);
    }
    println!("{what}: {}", if exact { "bit-exact" } else { "within 1e-4" });
}

#[test]
fn a_fixed_seed_trains_the_recorded_prior_and_surface() {
    let scene = tiny_room();
    let dir = tempfile::tempdir().unwrap();

    let mut pc = prior::config::PriorConfig::preset(prior::config::Preset::Indoor);
    pc.iterations = 120;
    pc.batch_rays = 256;
    pc.density_components = 4;
    pc.appearance_components = 8;
    pc.max_samples_per_ray = 96;
    pc.depth_weight = 0.1;
    pc.free_space_from = 0.0;
    let mut pt = prior::train::Trainer::new(&scene, pc, 3).unwrap();
    while pt.step < 100 {
        pt.train_step().unwrap();
    }
    let prior_ckpt = dir.path().join("prior.safetensors");
    pt.save_checkpoint(&prior_ckpt).unwrap();
    check("prior", &fingerprint(&Tensors::load(&prior_ckpt).unwrap()), PRIOR);
    let frozen = pt.prior();

    let mut sc = surface::SurfaceConfig::preset(surface::Preset::Indoor);
    sc.iterations = 40;
    sc.batch_rays = 128;
    sc.sections = 24;
    sc.fine_samples = 8;
    sc.fine_sampler = surface::config::FineSampler::Prior;
    sc.curvature_until = 0.0;
    sc.multiview.enabled = true;
    sc.multiview.from = 0.0;
    sc.multiview.rays = 32;
    // The early sphere's crossings are far from the room's surfaces: a loose colour
    // threshold lets some source rays through the prior's check.
    sc.multiview.t0 = 0.3;
    sc.depth.enabled = true;
    sc.depth.from = 0.0;
    sc.depth.patches = 8;
    sc.sensor_depth.enabled = true;
    sc.mono.enabled = true;
    sc.mono.groups = 2;
    sc.mono.rays_per_group = 16;
    sc.sweep_points.weight = 1.0;
    sc.sweep_points.from = 0.0;
    let mut st = surface::Trainer::new(&scene, sc, Some(&frozen), 5).unwrap();
    let mut terms = surface::StepLog::default();
    for _ in 0..12 {
        let log = st.train_step().unwrap();
        assert!(!log.rolled_back, "step {}: rolled back", log.step);
        terms.multiview_rays += log.multiview_rays;
        terms.multiview_candidates += log.multiview_candidates;
        terms.depth_patches += log.depth_patches;
        terms.sensor_depth_rays += log.sensor_depth_rays;
        terms.mono_rays += log.mono_rays;
        terms.sweep_points_total = log.sweep_points_total;
    }
    println!("{terms:?}");
    // Every term the test pins took part.
    assert!(terms.multiview_rays > 0 && terms.sensor_depth_rays > 0 && terms.mono_rays > 0, "{terms:?}");
    assert!(terms.sweep_points_total > 0 && terms.depth_patches > 0, "{terms:?}");
    let surf_ckpt = dir.path().join("surface.safetensors");
    st.save_checkpoint(&surf_ckpt).unwrap();
    check("surface", &fingerprint(&Tensors::load(&surf_ckpt).unwrap()), SURFACE);
}

const PRIOR: &[(&str, f64, f64, [f32; 8])] = &[
    (
        "adam0.m",
        -5.136942183558979e-4,
        5.529770991738929e-6,
        [
            1.4803332e-9,
            -2.3372372e-6,
            8.9452186e-7,
            1.7874201e-7,
            -1.1599542e-5,
            -2.2466087e-7,
            -4.9149016e-6,
            3.2317868e-7,
        ],
    ),
    (
        "adam0.v",
        3.1797217334335582e-6,
        2.573855753676955e-14,
        [
            5.3485943e-19,
            2.5724735e-12,
            3.3593235e-13,
            6.254817e-14,
            2.9460406e-11,
            3.306356e-14,
            2.3979763e-11,
            3.6241106e-12,
        ],
    ),
    (
        "adam1.m",
        -2.571421053560737e-4,
        1.683893630850775e-9,
        [0e0, 6.848543e-10, 2.7602454e-9, -1.5804735e-8, -5.9797245e-10, 0e0, -1.7318317e-11, 4.5494146e-9],
    ),
    (
        "adam1.v",
        1.0107051323435662e-9,
        7.257583178186788e-21,
        [0e0, 1.6713692e-18, 6.043196e-17, 1.9421419e-16, 5.3817213e-19, 0e0, 3.981432e-21, 3.964156e-17],
    ),
    (
        "adam2.m",
        -2.55470369850741e-4,
        3.358511828114011e-8,
        [
            -1.8947611e-6,
            -5.9195094e-7,
            -2.1537119e-6,
            -1.0554972e-5,
            -5.5658275e-6,
            2.470327e-6,
            -9.266047e-7,
            2.9245066e-6,
        ],
    ),
    (
        "adam2.v",
        2.1729656426809042e-8,
        2.940259689191185e-18,
        [
            6.0289976e-12,
            1.5147177e-12,
            3.2742058e-12,
            9.4840955e-11,
            7.9361405e-12,
            9.712687e-12,
            1.5766046e-12,
            2.073077e-11,
        ],
    ),
    (
        "adam3.m",
        1.9250357812604888e0,
        3.1144550571508643e-3,
        [1.9128229e-6, 0e0, 0e0, 0e0, 0e0, -6.4714363e-6, 0e0, 0e0],
    ),
    (
        "adam3.v",
        8.401933242327065e-4,
        5.3441878038711855e-9,
        [6.809639e-13, 0e0, 0e0, 0e0, 0e0, 2.7776222e-11, 0e0, 0e0],
    ),
    ("adam4.m", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    ("adam4.v", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    (
        "appearance",
        5.213809371412317e2,
        1.7695517598990982e3,
        [
            -9.693749e-2,
            9.5117785e-2,
            -1.4576192e-2,
            -9.412442e-2,
            1.3887407e-1,
            2.5446163e-2,
            2.2857179e-1,
            -3.6777058e-1,
        ],
    ),
    (
        "basis",
        -7.926096766677801e-1,
        9.039888354334225e0,
        [
            1.618251e-1,
            5.7735544e-2,
            6.8929516e-2,
            -2.6300985e-2,
            -4.0558822e-2,
            1.3416687e-1,
            1.5047967e-1,
            -5.854521e-2,
        ],
    ),
    (
        "density",
        -1.0924919486114231e2,
        2.325516513054952e4,
        [
            3.5497814e-1,
            8.3686274e-1,
            -6.729308e-1,
            -5.9396726e-1,
            8.560031e-1,
            6.840202e-1,
            6.2066513e-1,
            -6.6046304e-1,
        ],
    ),
    (
        "mlp",
        -8.427221718176952e0,
        8.783090774656286e1,
        [
            -7.538258e-2,
            -7.801071e-3,
            3.7890255e-2,
            -1.2886092e-2,
            7.6225586e-2,
            3.7965406e-2,
            4.9850143e-2,
            -8.125436e-2,
        ],
    ),
];
const SURFACE: &[(&str, f64, f64, [f32; 8])] = &[
    (
        "adam0.m",
        7.043908060305414e-3,
        5.300013487383623e-4,
        [-3.7960288e-6, -7.31013e-6, -1.8935794e-5, 5.1697534e-6, 1.5908e-6, -3.3818253e-7, -6.84864e-6, -1.9420968e-6],
    ),
    (
        "adam0.v",
        2.6344961168725225e-4,
        4.95624872991203e-10,
        [
            3.9966964e-11,
            1.5237146e-10,
            3.225529e-10,
            2.990626e-11,
            1.5405068e-11,
            1.5586172e-13,
            7.342803e-11,
            1.0152776e-11,
        ],
    ),
    (
        "adam1.m",
        -4.531382701253488e0,
        1.8853787720107062e0,
        [1.3712769e-3, -3.878547e-4, 1.358731e-5, 1.2826624e-3, 1.6695439e-4, 3.0210606e-6, 1.9330105e-4, 4.9747503e-4],
    ),
    (
        "adam1.v",
        7.026826654253244e-1,
        6.1557594161699564e-2,
        [9.1310966e-7, 8.426234e-8, 7.976063e-11, 6.7254865e-7, 3.0143966e-7, 2.9507743e-11, 3.3603385e-7, 3.530438e-7],
    ),
    (
        "adam2.m",
        8.229272455511658e-2,
        9.834469223025263e-4,
        [
            -9.3561885e-6,
            1.18037184e-4,
            5.3112736e-10,
            6.537169e-5,
            1.74401e-5,
            1.4640005e-5,
            -1.5701357e-6,
            -1.13630156e-11,
        ],
    ),
    (
        "adam2.v",
        4.354613076036591e-4,
        3.31974917758184e-8,
        [
            4.760311e-11,
            3.9855768e-9,
            1.3700587e-16,
            2.270146e-9,
            1.2899706e-10,
            1.4992195e-9,
            3.071548e-11,
            5.7604355e-22,
        ],
    ),
    (
        "adam3.m",
        -5.385634955018759e-3,
        2.9005063868719908e-5,
        [
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
            -5.385635e-3,
        ],
    ),
    (
        "adam3.v",
        4.730952059617266e-5,
        2.238190739039685e-9,
        [4.730952e-5, 4.730952e-5, 4.730952e-5, 4.730952e-5, 4.730952e-5, 4.730952e-5, 4.730952e-5, 4.730952e-5],
    ),
    ("adam4.m", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    ("adam4.v", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    (
        "box",
        0e0,
        3.1576861048138856e0,
        [
            -7.2727275e-1,
            -9.0909094e-1,
            4.7272727e-1,
            7.2727275e-1,
            9.0909094e-1,
            -4.7272727e-1,
            -7.2727275e-1,
            -9.0909094e-1,
        ],
    ),
    (
        "color_mlp",
        4.689082082957611e0,
        4.457175017574543e1,
        [
            -1.8278201e-1,
            -6.7024276e-2,
            -5.5723008e-2,
            9.5751576e-2,
            -4.397028e-2,
            -3.1819887e-2,
            7.78943e-2,
            -4.2695027e-2,
        ],
    ),
    (
        "grid",
        -9.233548621658515e2,
        3.668887567033357e2,
        [8.361055e-3, 3.7282996e-2, 2.430053e-2, -9.649996e-3, -3.3210743e-2, -8.3498494e-4, 2.5904935e-3, 7.052394e-3],
    ),
    (
        "log_s",
        4.01017427444458e0,
        1.6081497711417114e1,
        [4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0],
    ),
    (
        "sdf_mlp",
        -2.1837406339259178e2,
        7.106623996394406e1,
        [
            -3.0311164e-3,
            -3.4907833e-5,
            -2.3110409e-1,
            1.3347655e-3,
            -1.2223658e-3,
            -2.2998175e-1,
            5.993697e-3,
            1.3501672e-3,
        ],
    ),
];
