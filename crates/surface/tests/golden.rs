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
        -5.078331371414085e-4,
        5.440984811258926e-6,
        [
            1.4803332e-9,
            -2.3359416e-6,
            8.8379113e-7,
            1.7811418e-7,
            -1.1579556e-5,
            -2.250721e-7,
            -4.8976826e-6,
            4.4477622e-7,
        ],
    ),
    (
        "adam0.v",
        3.1654355501489226e-6,
        2.5613202172917558e-14,
        [
            5.3485943e-19,
            2.5763666e-12,
            3.2851619e-13,
            6.200635e-14,
            2.9360334e-11,
            3.303353e-14,
            2.3763502e-11,
            3.1383771e-12,
        ],
    ),
    (
        "adam1.m",
        -2.558357906511866e-4,
        1.6835678356349072e-9,
        [0e0, 6.8275363e-10, 2.7943354e-9, -1.581952e-8, -5.941786e-10, 0e0, -1.7349377e-11, 4.5437756e-9],
    ),
    (
        "adam1.v",
        1.0091598959167195e-9,
        7.240252585382694e-21,
        [0e0, 1.6724153e-18, 6.070805e-17, 1.9418086e-16, 5.3248816e-19, 0e0, 3.993508e-21, 3.9709245e-17],
    ),
    (
        "adam2.m",
        -2.551582926266782e-4,
        3.3468511971108636e-8,
        [
            -1.8928044e-6,
            -5.915834e-7,
            -2.1572741e-6,
            -1.0551586e-5,
            -5.5382466e-6,
            2.4596588e-6,
            -9.220101e-7,
            2.9182863e-6,
        ],
    ),
    (
        "adam2.v",
        2.165003992859446e-8,
        2.9215585821687304e-18,
        [
            6.007373e-12,
            1.5111021e-12,
            3.268134e-12,
            9.461776e-11,
            7.853258e-12,
            9.661659e-12,
            1.5662093e-12,
            2.0633405e-11,
        ],
    ),
    (
        "adam3.m",
        1.9221765542730727e0,
        3.1056858137860884e-3,
        [1.9034514e-6, 0e0, 0e0, 0e0, 0e0, -6.458076e-6, 0e0, 0e0],
    ),
    (
        "adam3.v",
        8.373437178920729e-4,
        5.312775864201668e-9,
        [6.7430425e-13, 0e0, 0e0, 0e0, 0e0, 2.7678616e-11, 0e0, 0e0],
    ),
    ("adam4.m", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    ("adam4.v", -0e0, -0e0, [0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0, 0e0]),
    (
        "appearance",
        5.188985023327696e2,
        1.7696785084755882e3,
        [
            -9.6964575e-2,
            9.5168106e-2,
            -1.4615997e-2,
            -9.4063334e-2,
            1.3871431e-1,
            2.5457975e-2,
            2.2867057e-1,
            -3.6774522e-1,
        ],
    ),
    (
        "basis",
        -7.925994149263715e-1,
        9.039926870606303e0,
        [1.6182491e-1, 5.7735097e-2, 6.893233e-2, -2.6300069e-2, -4.0560797e-2, 1.341689e-1, 1.504774e-1, -5.854507e-2],
    ),
    (
        "density",
        -1.0942826025674003e2,
        2.3222429422790003e4,
        [3.5499552e-1, 8.369004e-1, -6.729324e-1, -5.940166e-1, 8.557633e-1, 6.841092e-1, 6.2136143e-1, -6.5981e-1],
    ),
    (
        "mlp",
        -8.432534373925591e0,
        8.783030977322392e1,
        [
            -7.537732e-2,
            -7.801071e-3,
            3.7890255e-2,
            -1.2886092e-2,
            7.622554e-2,
            3.7965555e-2,
            4.9850143e-2,
            -8.125436e-2,
        ],
    ),
];
const SURFACE: &[(&str, f64, f64, [f32; 8])] = &[
    (
        "adam0.m",
        2.1098794625314252e-2,
        5.141033412132922e-4,
        [
            1.1200455e-7,
            -6.6717485e-6,
            -4.3695785e-5,
            3.89324e-6,
            1.0531598e-6,
            -2.0241835e-6,
            -2.2740237e-6,
            -3.0226383e-7,
        ],
    ),
    (
        "adam0.v",
        2.54056738225207e-4,
        4.789020989085523e-10,
        [
            6.8740057e-12,
            8.552171e-11,
            9.583392e-10,
            1.4433511e-11,
            2.0588697e-11,
            5.9704594e-12,
            3.6595026e-11,
            1.1591149e-12,
        ],
    ),
    (
        "adam1.m",
        -4.971911842539397e0,
        1.8995905733637348e0,
        [
            1.5663069e-3,
            8.117444e-5,
            1.4920386e-5,
            -2.0697428e-4,
            8.6900033e-4,
            3.3117847e-6,
            2.1550202e-4,
            2.7056903e-4,
        ],
    ),
    (
        "adam1.v",
        7.079835238203394e-1,
        6.231360977394331e-2,
        [
            8.6979946e-7,
            1.40965035e-8,
            8.385564e-11,
            9.3196957e-7,
            4.4170073e-7,
            3.290689e-11,
            5.9457375e-7,
            7.3116746e-7,
        ],
    ),
    (
        "adam2.m",
        9.27612829101282e-2,
        9.40836157115228e-4,
        [
            -9.142345e-6,
            1.2359473e-4,
            7.8391804e-10,
            6.346713e-5,
            2.055489e-5,
            2.572438e-5,
            -1.2219818e-6,
            -1.4515752e-11,
        ],
    ),
    (
        "adam2.v",
        4.4983581753153633e-4,
        3.421294178572236e-8,
        [
            4.9211118e-11,
            4.127014e-9,
            1.5400479e-16,
            2.3675453e-9,
            1.5032565e-10,
            1.2273905e-9,
            4.2219034e-11,
            7.4678067e-22,
        ],
    ),
    (
        "adam3.m",
        -4.050412215292454e-3,
        1.6405839113790323e-5,
        [
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
            -4.050412e-3,
        ],
    ),
    (
        "adam3.v",
        4.721317964140326e-5,
        2.229084331851415e-9,
        [4.721318e-5, 4.721318e-5, 4.721318e-5, 4.721318e-5, 4.721318e-5, 4.721318e-5, 4.721318e-5, 4.721318e-5],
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
        4.387400100938976e0,
        4.457716077056635e1,
        [
            -1.8277739e-1,
            -6.706388e-2,
            -5.6367267e-2,
            9.5846474e-2,
            -4.394851e-2,
            -3.215988e-2,
            7.802084e-2,
            -4.268507e-2,
        ],
    ),
    (
        "grid",
        -8.458080595327092e2,
        3.6745567515790987e2,
        [
            -4.542043e-3,
            3.6746465e-2,
            2.0701073e-2,
            4.495506e-2,
            -2.8627912e-2,
            1.6713322e-3,
            -7.2274758e-3,
            1.4908504e-2,
        ],
    ),
    (
        "log_s",
        4.01017427444458e0,
        1.6081497711417114e1,
        [4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0, 4.0101743e0],
    ),
    (
        "sdf_mlp",
        -2.1876071965077426e2,
        7.106484529739329e1,
        [
            -2.8216916e-3,
            -1.6356035e-3,
            -2.3137341e-1,
            4.552552e-3,
            -1.9249516e-3,
            -2.2988133e-1,
            4.6075275e-3,
            4.55886e-4,
        ],
    ),
];
