//! Volume rendering: every backward pass against central finite differences through the
//! engine's harness, and forward results against closed forms.

use engine::gradcheck::{check, Tolerance};
use render::volume::{self, RenderGrads, RenderOptions};
use render::Rng;

/// Rays with 7, 0, 5, 9 and 1 samples at increasing, unevenly spaced `t`.
fn layout(rng: &mut Rng) -> (Vec<u32>, Vec<f32>, Vec<f32>) {
    let counts = [7u32, 0, 5, 9, 1];
    let mut offsets = vec![0u32];
    let (mut t, mut deltas) = (Vec::new(), Vec::new());
    for c in counts {
        let mut tt = rng.range(0.1, 0.5);
        for _ in 0..c {
            let d = rng.range(0.05, 0.3);
            t.push(tt);
            deltas.push(d);
            tt += d;
        }
        offsets.push(offsets[offsets.len() - 1] + c);
    }
    (offsets, t, deltas)
}

/// The outputs the checks differentiate, concatenated: colour (n×3), depth, opacity, then
/// the per-sample weights (which carry ∂L/∂w for quantities rendered elsewhere).
fn flatten(out: &render::RenderOutput) -> Vec<f32> {
    [&out.color[..], &out.depth, &out.opacity, &out.weights].concat()
}

/// Splits the harness's output weights back into the upstream gradients of `flatten`.
fn split(r: &[f32], n: usize) -> (&[f32], &[f32], &[f32], &[f32]) {
    let (c, rest) = r.split_at(3 * n);
    let (d, rest) = rest.split_at(n);
    let (o, w) = rest.split_at(n);
    (c, d, o, w)
}

fn grads<'a>(r: &'a [f32], n: usize) -> RenderGrads<'a> {
    let (c, d, o, w) = split(r, n);
    RenderGrads { color: Some(c), depth: Some(d), opacity: Some(o), weights: Some(w) }
}

// Analytic result checked (see the `volume` module docs): with
// u_i = g_C·c_i + g_D t_i + g_O − g_C·b + g_w,i and R_i the suffix render of u behind i,
// ∂L/∂σ_i = δ_i (1 − α_i) T_i (u_i − R_i) and ∂L/∂c_i = w_i g_C.
#[test]
fn density_backward_matches_finite_differences() {
    let mut rng = Rng::new(11);
    let (offsets, t, deltas) = layout(&mut rng);
    let m = t.len();
    let n = offsets.len() - 1;
    let sigma: Vec<f32> = (0..m).map(|_| rng.range(0.2, 3.0)).collect();
    let colors: Vec<f32> = (0..3 * m).map(|_| rng.range(0.0, 1.0)).collect();
    // Termination off so the function is smooth everywhere; a non-trivial background so
    // its (1 − O)·b term is exercised.
    let opts = RenderOptions { background: [0.3, 0.8, 0.55], termination: 0.0 };
    let tol = Tolerance { max_params: m, ..Default::default() };
    let report = check(
        "render_density",
        &sigma,
        &colors,
        |s, c| flatten(&volume::render_density(&offsets, &t, &deltas, s, c, &opts)),
        |s, c, r| {
            let g = volume::render_density_backward(&offsets, &t, &deltas, s, c, &opts, &grads(r, n));
            (g.opacity, g.color)
        },
        tol,
    )
    .unwrap();
    assert!(report.checked >= m);
}

// Same result with α_i as the variable: ∂L/∂α_i = T_i (u_i − R_i).
#[test]
fn alpha_backward_matches_finite_differences() {
    let mut rng = Rng::new(12);
    let (offsets, t, _) = layout(&mut rng);
    let m = t.len();
    let n = offsets.len() - 1;
    let alpha: Vec<f32> = (0..m).map(|_| rng.range(0.05, 0.7)).collect();
    let colors: Vec<f32> = (0..3 * m).map(|_| rng.range(0.0, 1.0)).collect();
    let opts = RenderOptions { background: [1.0, 0.2, 0.4], termination: 0.0 };
    let tol = Tolerance { max_params: m, ..Default::default() };
    check(
        "render_alpha",
        &alpha,
        &colors,
        |a, c| flatten(&volume::render_alpha(&offsets, &t, a, c, &opts)),
        |a, c, r| {
            let g = volume::render_alpha_backward(&offsets, &t, a, c, &opts, &grads(r, n));
            (g.opacity, g.color)
        },
        tol,
    )
    .unwrap();
}

// Early termination: the forward drops samples from the first with T < 1e-4 on; the
// backward must differentiate the same truncated function (zero gradients there, and
// suffix sums that stop at the same sample). The transmittance before the cut-off sample
// is e^{-9.5} ≈ 7.5e-5, far enough below 1e-4 that the ±h probes never move the cut.
#[test]
fn terminated_render_backward_matches_finite_differences() {
    let offsets = vec![0u32, 5, 8];
    let t = vec![0.1, 0.3, 0.5, 0.7, 0.9, 0.2, 0.4, 0.6];
    let deltas = vec![0.2f32; 8];
    let sigma = vec![2.5, 45.0, 5.0, 5.0, 5.0, 1.0, 2.0, 0.5];
    let mut rng = Rng::new(13);
    let colors: Vec<f32> = (0..24).map(|_| rng.range(0.0, 1.0)).collect();
    let opts = RenderOptions { background: [0.5, 0.5, 1.0], termination: 1e-4 };
    let out = volume::render_density(&offsets, &t, &deltas, &sigma, &colors, &opts);
    assert!(out.weights[2..5].iter().all(|&w| w == 0.0), "{:?}", out.weights);
    assert!(out.weights[..2].iter().all(|&w| w > 0.0));
    let tol = Tolerance { max_params: 8, ..Default::default() };
    check(
        "render_density_terminated",
        &sigma,
        &colors,
        |s, c| flatten(&volume::render_density(&offsets, &t, &deltas, s, c, &opts)),
        |s, c, r| {
            let g = volume::render_density_backward(&offsets, &t, &deltas, s, c, &opts, &grads(r, 2));
            assert!(g.opacity[2..5].iter().chain(&g.color[6..15]).all(|&v| v == 0.0));
            (g.opacity, g.color)
        },
        tol,
    )
    .unwrap();
    // The same cut in alpha form. Alphas near 1 would put the cut within ±h of the probes,
    // so this one uses a higher threshold: T = 0.6·0.05 = 0.03 before the third sample,
    // against 0.05.
    let alpha = [0.4f32, 0.95, 0.5, 0.3, 0.6];
    let opts = RenderOptions { termination: 0.05, ..opts };
    assert!(volume::render_alpha(&offsets[..2], &t[..5], &alpha, &colors[..15], &opts).weights[2..]
        .iter()
        .all(|&w| w == 0.0));
    check(
        "render_alpha_terminated",
        &alpha,
        &colors[..15],
        |a, c| flatten(&volume::render_alpha(&offsets[..2], &t[..5], a, c, &opts)),
        |a, c, r| {
            let g = volume::render_alpha_backward(&offsets[..2], &t[..5], a, c, &opts, &grads(r, 1));
            (g.opacity, g.color)
        },
        Tolerance { max_params: 5, ..Default::default() },
    )
    .unwrap();
}

// With only ∂L/∂O = 1 the gradient is ∂O/∂σ_i = δ_i T_N = δ_i (1 − O) for every sample.
#[test]
fn opacity_gradient_is_delta_times_final_transmittance() {
    let mut rng = Rng::new(14);
    let (offsets, t, deltas) = layout(&mut rng);
    let m = t.len();
    let sigma: Vec<f32> = (0..m).map(|_| rng.range(0.2, 3.0)).collect();
    let colors = vec![0.5f32; 3 * m];
    let opts = RenderOptions { termination: 0.0, ..Default::default() };
    let out = volume::render_density(&offsets, &t, &deltas, &sigma, &colors, &opts);
    let ones = vec![1.0f32; offsets.len() - 1];
    let g = volume::render_density_backward(
        &offsets,
        &t,
        &deltas,
        &sigma,
        &colors,
        &opts,
        &RenderGrads { opacity: Some(&ones), ..Default::default() },
    );
    for r in 0..offsets.len() - 1 {
        for i in offsets[r] as usize..offsets[r + 1] as usize {
            let expected = deltas[i] * (1.0 - out.opacity[r]);
            assert!((g.opacity[i] - expected).abs() < 1e-5, "ray {r} sample {i}: {} vs {expected}", g.opacity[i]);
        }
    }
}

// A slab of constant density σ and colour c over [a, b] sampled at a fixed step: the
// transmittance telescopes to exactly exp(−σ (b − a)), so O = 1 − e^{−σL} and
// C = c·O + bg·(1 − O); the depth approaches the continuous expectation
// ∫ t σ e^{−σ(t−a)} dt over [a, b] as the step shrinks.
#[test]
fn constant_slab_matches_analytic_transmittance() {
    let (a, b, sigma) = (0.5f32, 1.7f32, 2.0f32);
    let c = [0.2f32, 0.6, 0.9];
    let bg = [1.0f32, 1.0, 1.0];
    for steps in [12usize, 120, 1200] {
        let step = (b - a) / steps as f32;
        let t: Vec<f32> = (0..steps).map(|k| a + k as f32 * step).collect();
        let deltas = vec![step; steps];
        let s = vec![sigma; steps];
        let colors: Vec<f32> = (0..steps).flat_map(|_| c).collect();
        let opts = RenderOptions { background: bg, termination: 0.0 };
        let out = volume::render_density(&[0, steps as u32], &t, &deltas, &s, &colors, &opts);
        let trans = (-(sigma as f64) * (b - a) as f64).exp() as f32;
        assert!((out.opacity[0] - (1.0 - trans)).abs() < 2e-5, "{steps}: {} vs {}", out.opacity[0], 1.0 - trans);
        for k in 0..3 {
            let expected = c[k] * (1.0 - trans) + bg[k] * trans;
            assert!((out.color[k] - expected).abs() < 2e-5, "{steps}: channel {k}");
        }
        // ∫_a^b t σ e^{−σ(t−a)} dt = a(1 − e^{−σL}) + [1 − e^{−σL}(1 + σL)]/σ.
        let (l, sd) = ((b - a) as f64, sigma as f64);
        let e = (-sd * l).exp();
        let depth = a as f64 * (1.0 - e) + (1.0 - e * (1.0 + sd * l)) / sd;
        // Left-endpoint samples see each interval's mass at its start: error ≤ step.
        assert!((out.depth[0] as f64 - depth).abs() < step as f64, "{steps}: {} vs {depth}", out.depth[0]);
    }
}

// A batch large enough to take the parallel path gives, ray for ray, what rendering each
// ray alone (the sequential path) gives, forward and backward.
#[test]
fn parallel_batches_match_single_rays() {
    let mut rng = Rng::new(15);
    let n = 700;
    let mut offsets = vec![0u32];
    for _ in 0..n {
        let c = (rng.next_u64() % 96) as u32;
        offsets.push(offsets[offsets.len() - 1] + c);
    }
    let m = offsets[n] as usize;
    assert!(m > 1 << 15);
    let t: Vec<f32> = (0..m).map(|i| 0.01 * (i % 97) as f32).collect();
    let deltas = vec![0.01f32; m];
    let sigma: Vec<f32> = (0..m).map(|_| rng.range(0.0, 20.0)).collect();
    let colors: Vec<f32> = (0..3 * m).map(|_| rng.uniform()).collect();
    let opts = RenderOptions::default().with_background([0.1, 0.2, 0.3]);
    let gc: Vec<f32> = (0..3 * n).map(|_| rng.range(-1.0, 1.0)).collect();
    let gd: Vec<f32> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
    let g = RenderGrads { color: Some(&gc), depth: Some(&gd), ..Default::default() };
    let out = volume::render_density(&offsets, &t, &deltas, &sigma, &colors, &opts);
    let back = volume::render_density_backward(&offsets, &t, &deltas, &sigma, &colors, &opts, &g);
    for r in (0..n).step_by(37) {
        let (s0, s1) = (offsets[r] as usize, offsets[r + 1] as usize);
        let one = [0, (s1 - s0) as u32];
        let o1 =
            volume::render_density(&one, &t[s0..s1], &deltas[s0..s1], &sigma[s0..s1], &colors[3 * s0..3 * s1], &opts);
        assert_eq!(o1.color, out.color[3 * r..3 * r + 3]);
        assert_eq!(o1.depth[0], out.depth[r]);
        assert_eq!(o1.weights, out.weights[s0..s1]);
        let g1 = RenderGrads { color: Some(&gc[3 * r..3 * r + 3]), depth: Some(&gd[r..r + 1]), ..Default::default() };
        let b1 = volume::render_density_backward(
            &one,
            &t[s0..s1],
            &deltas[s0..s1],
            &sigma[s0..s1],
            &colors[3 * s0..3 * s1],
            &opts,
            &g1,
        );
        assert_eq!(b1.opacity, back.opacity[s0..s1]);
        assert_eq!(b1.color, back.color[3 * s0..3 * s1]);
    }
}

// Σ w_i v_i: ∂/∂w_i = g·v_i, ∂/∂v_i = w_i g.
#[test]
fn accumulate_backward_matches_finite_differences() {
    let mut rng = Rng::new(16);
    let (offsets, _, _) = layout(&mut rng);
    let m = offsets[offsets.len() - 1] as usize;
    let n = offsets.len() - 1;
    let w: Vec<f32> = (0..m).map(|_| rng.uniform()).collect();
    let v: Vec<f32> = (0..3 * m).map(|_| rng.range(-1.0, 1.0)).collect();
    check(
        "accumulate",
        &w,
        &v,
        |w, v| volume::accumulate(&offsets, w, v, 3),
        |w, v, r| {
            assert_eq!(r.len(), 3 * n);
            volume::accumulate_backward(&offsets, w, v, 3, r)
        },
        Tolerance { max_params: m, ..Default::default() },
    )
    .unwrap();
}

// D/O: ∂/∂D = 1/O, ∂/∂O = −D/O².
#[test]
fn normalized_depth_backward_matches_finite_differences() {
    let depth = vec![0.4f32, 1.3, 2.2, 0.05];
    let opacity = vec![0.5f32, 0.9, 0.33, 0.7];
    let eps = 1e-3;
    check(
        "normalized_depth",
        &depth,
        &opacity,
        |d, o| volume::normalized_depth(d, o, eps),
        |d, o, r| volume::normalized_depth_backward(d, o, eps, r),
        Tolerance::default(),
    )
    .unwrap();
}

// Chaining a weight-rendered quantity (normals) through `RenderGrads::weights`: the
// gradient of Σ w_i n_i with respect to σ through the weights equals finite differences.
#[test]
fn rendering_normals_through_weight_gradients() {
    let mut rng = Rng::new(17);
    let (offsets, t, deltas) = layout(&mut rng);
    let m = t.len();
    let sigma: Vec<f32> = (0..m).map(|_| rng.range(0.2, 3.0)).collect();
    let normals: Vec<f32> = (0..3 * m).map(|_| rng.range(-1.0, 1.0)).collect();
    let colors = vec![0.0f32; 3 * m];
    let opts = RenderOptions { termination: 0.0, ..Default::default() };
    check(
        "normals_via_weights",
        &sigma,
        &normals,
        |s, nn| {
            let out = volume::render_density(&offsets, &t, &deltas, s, &colors, &opts);
            volume::accumulate(&offsets, &out.weights, nn, 3)
        },
        |s, nn, r| {
            let out = volume::render_density(&offsets, &t, &deltas, s, &colors, &opts);
            let (d_w, d_n) = volume::accumulate_backward(&offsets, &out.weights, nn, 3, r);
            let g = RenderGrads { weights: Some(&d_w), ..Default::default() };
            let back = volume::render_density_backward(&offsets, &t, &deltas, s, &colors, &opts, &g);
            (back.opacity, d_n)
        },
        Tolerance { max_params: m, ..Default::default() },
    )
    .unwrap();
}
