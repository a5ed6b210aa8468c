//! Every backward pass of the engine against central finite differences, through one
//! harness (`engine::gradcheck::check`): each encoding, each MLP configuration, and their
//! compositions (encoding → MLP), for parameter and input gradients.

use engine::encodings::Rng;
use engine::gradcheck::{check, Tolerance};
use engine::{
    Activation, DenseGrid, Encoding, Frequency, HashGrid, HashGridConfig, Mlp, MlpConfig, TensorfVm, Workspace,
};
use std::cell::RefCell;

fn points(n: usize, seed: u64) -> Vec<f32> {
    let mut r = Rng::new(seed);
    (0..n * 3).map(|_| r.range(0.05, 0.95)).collect()
}

/// Runs the harness on an encoding (parameters and inputs).
fn check_encoding<E: Encoding>(name: &str, enc: E, x: &[f32], tol: Tolerance) {
    let params = enc.params().to_vec();
    let enc = RefCell::new(enc);
    let n = x.len() / enc.borrow().input_dim();
    let eval = |p: &[f32], xx: &[f32]| {
        let mut e = enc.borrow_mut();
        e.params_mut().copy_from_slice(p);
        let mut out = vec![0.0; n * e.output_dim()];
        e.forward(xx, &mut out);
        out
    };
    let analytic = |p: &[f32], xx: &[f32], d: &[f32]| {
        let mut e = enc.borrow_mut();
        e.params_mut().copy_from_slice(p);
        let mut dp = vec![0.0; p.len()];
        let mut dx = vec![0.0; xx.len()];
        e.backward(xx, d, &mut dp, Some(&mut dx));
        (dp, dx)
    };
    let r = check(name, &params, x, eval, analytic, tol).unwrap_or_else(|e| panic!("{e}"));
    assert!(r.checked > 0);
}

/// Runs the harness on an MLP (effective-weight gradients mapped to parameters, inputs).
fn check_mlp(name: &str, mlp: Mlp, x: &[f32], tol: Tolerance) {
    let n = x.len() / mlp.config.input;
    let params = mlp.params.clone();
    let mlp = RefCell::new(mlp);
    let eval = |p: &[f32], xx: &[f32]| {
        let mut m = mlp.borrow_mut();
        m.params.copy_from_slice(p);
        let w = m.effective_weights();
        let mut ws = Workspace::default();
        m.forward(&w, xx, n, &mut ws).to_vec()
    };
    let analytic = |p: &[f32], xx: &[f32], d: &[f32]| {
        let mut m = mlp.borrow_mut();
        m.params.copy_from_slice(p);
        let w = m.effective_weights();
        let mut ws = Workspace::default();
        m.forward(&w, xx, n, &mut ws);
        let mut g = vec![0.0; m.grad_len()];
        let mut dx = vec![0.0; xx.len()];
        m.backward(&w, xx, d, &mut ws, &mut g, Some(&mut dx));
        (m.param_gradient(&g), dx)
    };
    check(name, &params, x, eval, analytic, tol).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn frequency_encoding() {
    let x: Vec<f32> = points(6, 1).iter().map(|v| v * 2.0 - 1.0).collect();
    check_encoding("frequency", Frequency::new(3, 6), &x, Tolerance { h: 1e-3, ..Default::default() });
}

#[test]
fn dense_grid() {
    check_encoding("dense grid", DenseGrid::new(7, 3, 0.5, 2), &points(8, 2), Tolerance::default());
}

#[test]
fn hash_grid_dense_and_hashed_levels() {
    let cfg = HashGridConfig { levels: 4, features: 2, log2_table_size: 9, base_res: 4, max_res: 24 };
    let mut g = HashGrid::new(cfg, 3);
    assert!(g.hashed.iter().any(|h| *h) && g.hashed.iter().any(|h| !*h), "test covers both kinds of level");
    let mut r = Rng::new(9);
    g.params.iter_mut().for_each(|p| *p = r.range(-0.5, 0.5));
    check_encoding("hash grid", g, &points(6, 3), Tolerance { h: 5e-4, ..Default::default() });
}

#[test]
fn hash_grid_masked_levels_get_no_gradient() {
    let cfg = HashGridConfig { levels: 4, features: 2, log2_table_size: 10, base_res: 4, max_res: 32 };
    let mut g = HashGrid::new(cfg, 4);
    g.active_levels = 2;
    let x = points(16, 4);
    let mut out = vec![0.0; 16 * 8];
    g.forward(&x, &mut out);
    assert!(out.chunks(8).all(|o| o[4..].iter().all(|v| *v == 0.0)));
    let mut dp = vec![0.0; g.params.len()];
    g.backward(&x, &vec![1.0; 16 * 8], &mut dp, None);
    assert!(dp[g.offsets[2] * 2..].iter().all(|v| *v == 0.0));
    assert!(dp[..g.offsets[2] * 2].iter().any(|v| *v != 0.0));
}

#[test]
fn hash_grid_parallel_paths_match_sequential() {
    let cfg = HashGridConfig { levels: 6, features: 2, log2_table_size: 12, base_res: 8, max_res: 128 };
    let mut g = HashGrid::new(cfg, 5);
    let mut r = Rng::new(1);
    g.params.iter_mut().for_each(|p| *p = r.range(-1.0, 1.0));
    let x = points(3000, 6);
    let d: Vec<f32> = (0..3000 * 12).map(|_| r.range(-1.0, 1.0)).collect();
    let (mut o1, mut o2) = (vec![0.0; 3000 * 12], vec![0.0; 3000 * 12]);
    g.forward(&x, &mut o1);
    g.forward_parallel(&x, &mut o2);
    assert_eq!(o1, o2);
    let (mut d1, mut d2) = (vec![0.0; g.params.len()], vec![0.0; g.params.len()]);
    let (mut x1, mut x2) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    g.backward(&x, &d, &mut d1, Some(&mut x1));
    g.backward_levels(&x, &d, &mut d2);
    g.input_gradient(&x, &d, &mut x2);
    assert_eq!(d1, d2);
    assert_eq!(x1, x2);
}

#[test]
fn tensorf_vm() {
    check_encoding("tensorf vm", TensorfVm::new([6, 7, 5], 3, 0.5, 5), &points(6, 5), Tolerance::default());
}

#[test]
fn tensorf_parallel_backward_matches_sequential() {
    let t = TensorfVm::new([9, 11, 7], 5, 0.5, 12);
    let x = points(2000, 13);
    let mut r = Rng::new(4);
    let d: Vec<f32> = (0..2000 * 15).map(|_| r.range(-1.0, 1.0)).collect();
    let (mut a, mut b) = (vec![0.0; t.params.len()], vec![0.0; t.params.len()]);
    t.backward(&x, &d, &mut a, None);
    t.backward_modes(&x, &d, &mut b);
    for (p, q) in a.iter().zip(&b) {
        assert!((p - q).abs() <= 1e-4 * (1.0 + p.abs()), "{p} vs {q}");
    }
    let (mut o1, mut o2) = (vec![0.0; 2000 * 15], vec![0.0; 2000 * 15]);
    t.forward(&x, &mut o1);
    t.forward_parallel(&x, &mut o2);
    assert_eq!(o1, o2);
}

#[test]
fn tensorf_region_resample_keeps_values_inside() {
    let t = TensorfVm::new([9, 9, 9], 2, 0.5, 14);
    let (lo, hi) = ([0.25f32, 0.0, 0.5], [0.75f32, 0.5, 1.0]);
    let u = t.resample_region(lo, hi, [17, 17, 17]); // old vertices stay vertices
    let q = [0.5f32, 0.25, 0.75]; // an old vertex inside the region
    let q_new = [(q[0] - lo[0]) / (hi[0] - lo[0]), (q[1] - lo[1]) / (hi[1] - lo[1]), (q[2] - lo[2]) / (hi[2] - lo[2])];
    let (mut a, mut b) = (vec![0.0; 6], vec![0.0; 6]);
    t.forward(&q, &mut a);
    u.forward(&q_new, &mut b);
    for (p, r) in a.iter().zip(&b) {
        assert!((p - r).abs() < 1e-5, "{p} vs {r}");
    }
}

#[test]
fn tensorf_resample_keeps_values() {
    let t = TensorfVm::new([5, 5, 5], 2, 0.5, 6);
    let u = t.resample([9, 9, 9]); // vertices of the old grid are vertices of the new one
    let x = vec![0.25, 0.5, 0.75, 0.0, 1.0, 0.5];
    let (mut a, mut b) = (vec![0.0; 12], vec![0.0; 12]);
    t.forward(&x, &mut a);
    u.forward(&x, &mut b);
    for (p, q) in a.iter().zip(&b) {
        assert!((p - q).abs() < 1e-5);
    }
}

fn config(input: usize, hidden: usize, layers: usize, act: Activation, out_act: Activation) -> MlpConfig {
    MlpConfig {
        input,
        output: 4,
        hidden,
        hidden_layers: layers,
        activation: act,
        output_activation: out_act,
        skips: vec![],
        weight_norm: false,
    }
}

#[test]
fn mlp_activations() {
    let x: Vec<f32> = points(5, 7).iter().map(|v| v - 0.5).collect();
    for (name, act, out) in [
        ("softplus", Activation::Softplus { beta: 10.0 }, Activation::None),
        ("sigmoid", Activation::Sigmoid, Activation::Sigmoid),
        ("relu", Activation::Relu, Activation::None),
        ("linear", Activation::None, Activation::Softplus { beta: 1.0 }),
    ] {
        check_mlp(name, Mlp::new(config(3, 16, 2, act, out), 11), &x, Tolerance::default());
    }
}

#[test]
fn mlp_widths() {
    let x: Vec<f32> = points(3, 8).iter().map(|v| v - 0.5).collect();
    for w in [16, 64, 256] {
        let mut c = config(3, w, 2, Activation::Softplus { beta: 5.0 }, Activation::None);
        c.output = 2;
        check_mlp(&format!("width {w}"), Mlp::new(c, 12), &x, Tolerance { max_params: 32, ..Default::default() });
    }
}

#[test]
fn mlp_skip_and_weight_norm() {
    let x: Vec<f32> = points(4, 9).iter().map(|v| v - 0.5).collect();
    let mut c = config(3, 16, 4, Activation::Softplus { beta: 10.0 }, Activation::None);
    c.skips = vec![2];
    check_mlp("skip", Mlp::new(c.clone(), 13), &x, Tolerance::default());
    c.weight_norm = true;
    check_mlp("skip + weight norm", Mlp::new(c, 14), &x, Tolerance::default());
}

/// IDR's geometric initialisation gives an approximate sphere (the softplus offsets and the
/// finite width bend it): negative near the centre, positive far out, growing with the
/// radius in every direction; the inverted version flips the sign.
#[test]
fn neus_sdf_network_geometric_init_is_a_sphere() {
    let enc = Frequency::new(3, 6);
    let mut mlp = Mlp::new(MlpConfig::neus_sdf(enc.output_dim(), 8), 0);
    let mut r = Rng::new(3);
    let dirs: Vec<[f32; 3]> = (0..16)
        .map(|_| {
            let v = [r.normal(), r.normal(), r.normal()];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / n, v[1] / n, v[2] / n]
        })
        .collect();
    let radii = [0.05f32, 0.25, 0.5, 0.75, 1.0];
    for inverted in [false, true] {
        mlp.geometric_init(0.5, inverted, 3, 1);
        let w = mlp.effective_weights();
        let mut ws = Workspace::default();
        for d in &dirs {
            let x: Vec<f32> = radii.iter().flat_map(|t| [d[0] * t, d[1] * t, d[2] * t]).collect();
            let mut e = vec![0.0; radii.len() * enc.output_dim()];
            enc.forward(&x, &mut e);
            let s: Vec<f32> = mlp
                .forward(&w, &e, radii.len(), &mut ws)
                .chunks(9)
                .map(|o| if inverted { -o[0] } else { o[0] })
                .collect();
            assert!(s[0] < -0.1 && s[4] > 0.1, "sdf along {d:?}: {s:?}");
            assert!(s.windows(2).all(|p| p[1] > p[0]), "sdf grows with the radius: {s:?}");
        }
    }
}

/// Encoding → MLP, gradients flowing through both into parameters and inputs.
fn check_composition<E: Encoding>(name: &str, enc: E, hidden: usize, x: &[f32], tol: Tolerance) {
    let n = x.len() / 3;
    let mlp = Mlp::new(config(enc.output_dim(), hidden, 2, Activation::Softplus { beta: 10.0 }, Activation::None), 21);
    let (ne, nm) = (enc.num_params(), mlp.params.len());
    let mut params = enc.params().to_vec();
    params.extend_from_slice(&mlp.params);
    let state = RefCell::new((enc, mlp));
    let eval = |p: &[f32], xx: &[f32]| {
        let mut s = state.borrow_mut();
        s.0.params_mut().copy_from_slice(&p[..ne]);
        s.1.params.copy_from_slice(&p[ne..]);
        let mut f = vec![0.0; n * s.0.output_dim()];
        s.0.forward(xx, &mut f);
        let w = s.1.effective_weights();
        let mut ws = Workspace::default();
        s.1.forward(&w, &f, n, &mut ws).to_vec()
    };
    let analytic = |p: &[f32], xx: &[f32], d: &[f32]| {
        let mut s = state.borrow_mut();
        s.0.params_mut().copy_from_slice(&p[..ne]);
        s.1.params.copy_from_slice(&p[ne..]);
        let od = s.0.output_dim();
        let mut f = vec![0.0; n * od];
        s.0.forward(xx, &mut f);
        let w = s.1.effective_weights();
        let mut ws = Workspace::default();
        s.1.forward(&w, &f, n, &mut ws);
        let mut g = vec![0.0; s.1.grad_len()];
        let mut df = vec![0.0; n * od];
        s.1.backward(&w, &f, d, &mut ws, &mut g, Some(&mut df));
        let mut dp = vec![0.0; ne];
        let mut dx = vec![0.0; xx.len()];
        s.0.backward(xx, &df, &mut dp, Some(&mut dx));
        dp.extend(s.1.param_gradient(&g));
        (dp, dx)
    };
    let _ = nm;
    check(name, &params, x, eval, analytic, tol).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn compositions() {
    let x = points(5, 11);
    let cfg = HashGridConfig { levels: 3, features: 2, log2_table_size: 8, base_res: 3, max_res: 12 };
    let mut hg = HashGrid::new(cfg, 7);
    let mut r = Rng::new(2);
    hg.params.iter_mut().for_each(|p| *p = r.range(-0.5, 0.5));
    check_composition("hash grid → mlp", hg, 16, &x, Tolerance { h: 5e-4, ..Default::default() });
    check_composition("frequency → mlp", Frequency::new(3, 4), 16, &x, Tolerance::default());
    check_composition("tensorf vm → mlp", TensorfVm::new([5, 6, 7], 2, 0.5, 8), 16, &x, Tolerance::default());
    check_composition("dense grid → mlp", DenseGrid::new(5, 2, 0.5, 9), 16, &x, Tolerance::default());
}

/// The harness itself must fail on a wrong gradient (d/dx x² reported as 3x).
#[test]
fn harness_catches_a_wrong_gradient() {
    let x = vec![0.3f32, -0.7, 1.1];
    let eval = |_: &[f32], xx: &[f32]| xx.iter().map(|v| v * v).collect::<Vec<f32>>();
    let wrong = |_: &[f32], xx: &[f32], d: &[f32]| (vec![], xx.iter().zip(d).map(|(v, g)| 3.0 * v * g).collect());
    let right = |_: &[f32], xx: &[f32], d: &[f32]| (vec![], xx.iter().zip(d).map(|(v, g)| 2.0 * v * g).collect());
    assert!(check("wrong", &[], &x, eval, wrong, Tolerance::default()).is_err());
    assert!(check("right", &[], &x, eval, right, Tolerance::default()).is_ok());
}
