//! Golden test: a fixed seed gives the same trained state, so a change that is meant to
//! preserve behaviour (a refactor, a crate swap) can be checked to do so.
//!
//! A tiny built-in room trains a prior for a few steps with its preset's terms (free space
//! by the plane sweep, depth supervision), then a surface for a few steps with every
//! optional term switched on from the first step (multi-view rays, depth consistency, sensor depth, `+mono`, the sweep points, curvature, camera
//! free space, prior-guided fine points). Each checkpoint tensor is reduced to its sum,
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
        3.1439248293862326e-4,
        1.1866291292760772e-5,
        [1.4803332e-9, -8.040324e-7, 1.2152947e-6, 3.1610477e-7, -2.009048e-5, -4.695856e-7, 4.817232e-6, 2.1081111e-7],
    ),
    (
        "adam0.v",
        2.2192007304976872e-5,
        2.792955159195385e-12,
        [
            5.3485943e-19,
            3.713631e-12,
            1.5398668e-12,
            1.7412821e-13,
            1.0493234e-10,
            1.9992763e-13,
            5.9173805e-11,
            7.62163e-12,
        ],
    ),
    (
        "adam1.m",
        -5.806122113606101e-6,
        1.7306342562811677e-11,
        [0e0, -4.8445165e-10, 9.781537e-10, -1.3267484e-10, 1.29301795e-11, 0e0, -7.3655596e-11, 1.1563547e-9],
    ),
    (
        "adam1.v",
        1.1394299800396721e-11,
        7.748639174157222e-25,
        [0e0, 1.5408471e-19, 2.890379e-19, 3.651748e-18, 9.968285e-21, 0e0, 4.445412e-21, 2.4576638e-18],
    ),
    (
        "adam2.m",
        -2.8567786173994136e-5,
        1.3322949223635434e-9,
        [
            -1.1609933e-6,
            -8.0193956e-7,
            -4.7215806e-7,
            -2.283756e-6,
            -1.1535235e-6,
            1.2174385e-6,
            -1.0408726e-6,
            1.6294526e-6,
        ],
    ),
    (
        "adam2.v",
        6.764858585856144e-10,
        1.2010505630436585e-21,
        [
            7.033097e-13,
            3.668064e-13,
            2.9772796e-13,
            2.6365119e-12,
            5.2229466e-13,
            7.551056e-13,
            4.82074e-13,
            1.3904408e-12,
        ],
    ),
    (
        "adam3.m",
        1.9856091113460067e-2,
        1.266457920685892e-6,
        [8.627267e-8, 0e0, 0e0, 4.6408422e-7, 0e0, -9.192678e-7, -4.1020312e-13, 0e0],
    ),
    (
        "adam3.v",
        4.913679085590254e-7,
        2.426189916303635e-15,
        [3.4420626e-15, 0e0, 0e0, 4.597597e-14, 0e0, 3.7912257e-13, 3.7548978e-25, 0e0],
    ),
    ("adam4.m", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    ("adam4.v", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    (
        "appearance",
        1.8462754561520742e3,
        7.782283132601418e3,
        [
            -2.098516e-1,
            3.2141742e-1,
            1.6134101e-1,
            -3.4069303e-1,
            1.9551058e-1,
            1.0467777e-1,
            3.7707582e-1,
            -4.1903165e-1,
        ],
    ),
    (
        "basis",
        -9.73760232955101e-1,
        9.557210418224932e0,
        [1.4829817e-1, 4.4739623e-2, 5.451579e-2, -4.021392e-2, -5.542585e-2, 1.4801174e-1, 1.3696146e-1, -4.495795e-2],
    ),
    (
        "density",
        -1.1029037545319443e2,
        2.1497729657830027e4,
        [
            3.0804822e-1,
            7.636196e-1,
            -6.166961e-1,
            -5.7823455e-1,
            8.1965035e-1,
            6.7601216e-1,
            6.0462564e-1,
            -6.954522e-1,
        ],
    ),
    (
        "mlp",
        8.180436086876216e1,
        9.236710809314063e1,
        [
            -6.0837388e-2,
            -7.801071e-3,
            3.7890255e-2,
            -1.7920697e-2,
            7.622554e-2,
            2.3752552e-2,
            4.9795806e-2,
            -8.125436e-2,
        ],
    ),
];
const SURFACE: &[(&str, f64, f64, [f32; 8])] = &[
    (
        "adam0.m",
        1.7058562026643322e-2,
        4.7837024743558644e-4,
        [
            4.5207776e-6,
            8.7736385e-7,
            -9.877249e-6,
            3.0613802e-7,
            -2.1973887e-9,
            -9.419083e-8,
            -2.174534e-6,
            5.131456e-7,
        ],
    ),
    (
        "adam0.v",
        2.4158500197137025e-4,
        3.917600148310962e-10,
        [
            2.6827252e-11,
            5.9760855e-12,
            4.742263e-10,
            2.0283462e-12,
            1.1808071e-16,
            2.4307413e-14,
            1.0413198e-11,
            6.8376e-12,
        ],
    ),
    (
        "adam1.m",
        -4.663771234177929e0,
        1.686647921439545e0,
        [
            -2.55782e-3,
            -1.2070715e-4,
            1.1975713e-5,
            7.762923e-4,
            1.7158539e-4,
            3.8349876e-6,
            -3.3640116e-4,
            -3.7134773e-4,
        ],
    ),
    (
        "adam1.v",
        6.861216588167794e-1,
        5.552749980631871e-2,
        [2.3357672e-6, 8.038294e-9, 5.231513e-11, 7.127311e-7, 2.464935e-8, 2.9597304e-11, 2.6078266e-7, 1.8022547e-7],
    ),
    (
        "adam2.m",
        8.071957514839795e-2,
        8.063214387427156e-4,
        [
            -1.0356063e-5,
            1.0839152e-4,
            1.004503e-8,
            6.4569074e-5,
            1.2484925e-5,
            2.8470558e-5,
            4.1323506e-7,
            4.2867468e-10,
        ],
    ),
    (
        "adam2.v",
        3.7972343474815685e-4,
        2.5802083467120117e-8,
        [4.520437e-11, 2.9788905e-9, 7.542219e-17, 2.0157864e-9, 6.732218e-11, 6.98346e-10, 5.104436e-11, 4.308545e-19],
    ),
    (
        "adam3.m",
        -7.080076611600816e-4,
        5.01274848261369e-7,
        [
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
            -7.0800766e-4,
        ],
    ),
    (
        "adam3.v",
        7.888707841630094e-6,
        6.223171141059613e-11,
        [7.888708e-6, 7.888708e-6, 7.888708e-6, 7.888708e-6, 7.888708e-6, 7.888708e-6, 7.888708e-6, 7.888708e-6],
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
        4.3388405191362835e0,
        4.456538372428047e1,
        [
            -1.8286714e-1,
            -6.717345e-2,
            -5.9917327e-2,
            9.579783e-2,
            -4.286433e-2,
            -3.2332916e-2,
            7.759284e-2,
            -4.3032583e-2,
        ],
    ),
    (
        "grid",
        -1.1145781336297487e3,
        3.705834468307351e2,
        [4.4915073e-2, 1.60731e-2, 3.5171382e-2, 2.9505193e-2, 3.1830274e-2, -8.793591e-3, -5.4029305e-3, 2.6088877e-2],
    ),
    (
        "log_s",
        4.01017427444458e0,
        1.6081497711417114e1,
        [4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0],
    ),
    (
        "sdf_mlp",
        -2.1818071053329186e2,
        7.096701045098858e1,
        [
            -8.9899986e-5,
            1.3990159e-3,
            -2.3008329e-1,
            2.1995148e-3,
            -1.2913359e-3,
            -2.307077e-1,
            6.751951e-3,
            -2.673548e-4,
        ],
    ),
];
