//! Central finite differences against analytic backward passes.
//!
//! The scalar checked is L = Σ_j r_j · out_j with fixed pseudo-random weights r, so every
//! output contributes. For a parameter or input θ_i the analytic ∂L/∂θ_i is compared with
//! (L(θ + h/2 e_i) − L(θ − h/2 e_i)) / h. Points that sit on a kink (a ReLU switching, a
//! grid cell boundary crossed within ±h) are detected by central differences at h and h/2
//! that disagree, and skipped; at most a quarter of the probes may be skipped.

use crate::encodings::Rng;

#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    /// Finite-difference step.
    pub h: f32,
    /// Relative tolerance.
    pub rtol: f32,
    /// Absolute tolerance, relative to the largest analytic gradient of the kind checked.
    pub atol: f32,
    /// Parameters probed (the largest-gradient ones and random others).
    pub max_params: usize,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance { h: 1e-3, rtol: 3e-2, atol: 2e-3, max_params: 48 }
    }
}

/// What a check found.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub checked: usize,
    pub skipped_kinks: usize,
    pub max_rel_error: f32,
}

/// Checks `analytic(params, x, d_out) -> (d_params, d_x)` against finite differences of
/// `eval(params, x) -> outputs`. `d_x` may be empty when input gradients are not provided.
pub fn check<E, A>(
    name: &str,
    params: &[f32],
    x: &[f32],
    eval: E,
    analytic: A,
    tol: Tolerance,
) -> Result<Report, String>
where
    E: Fn(&[f32], &[f32]) -> Vec<f32>,
    A: Fn(&[f32], &[f32], &[f32]) -> (Vec<f32>, Vec<f32>),
{
    let out = eval(params, x);
    let mut rng = Rng::new(0x5eed);
    let r: Vec<f32> = (0..out.len()).map(|_| rng.range(-1.0, 1.0)).collect();
    let loss = |p: &[f32], xx: &[f32]| -> f64 { eval(p, xx).iter().zip(&r).map(|(a, b)| *a as f64 * *b as f64).sum() };
    let (dp, dx) = analytic(params, x, &r);
    if dp.len() != params.len() {
        return Err(format!("{name}: parameter gradient has {} values, expected {}", dp.len(), params.len()));
    }
    let mut report = Report::default();
    let mut failures = Vec::new();
    let mut probe = |what: &str, idx: usize, analytic_g: f32, scale: f32, f: &dyn Fn(f32) -> f64| {
        let h = tol.h;
        let (lp, l0, lm) = (f(h), f(0.0), f(-h));
        let (lp2, lm2) = (f(0.5 * h), f(-0.5 * h));
        let wide = ((lp - lm) / (2.0 * h as f64)) as f32;
        let central = ((lp2 - lm2) / h as f64) as f32;
        // f32 evaluation noise of the loss, divided by the step, is a floor on what can be resolved.
        let noise = (8e-7 * (l0.abs() + 1.0) / h as f64) as f32;
        let bound = |a: f32, b: f32| tol.atol * scale + tol.rtol * a.abs().max(b.abs()) + noise;
        // Smooth functions give central differences at h and h/2 that agree to O(h²); a kink
        // within ±h makes them disagree.
        if (wide - central).abs() > bound(wide, central) {
            report.skipped_kinks += 1;
            return;
        }
        report.checked += 1;
        let err = (central - analytic_g).abs();
        report.max_rel_error = report.max_rel_error.max(err / analytic_g.abs().max(central.abs()).max(1e-12));
        if err > bound(central, analytic_g) {
            failures.push(format!("{what}[{idx}]: analytic {analytic_g:.6e}, finite difference {central:.6e}"));
        }
    };
    // Parameters: the largest analytic gradients plus random others.
    if !params.is_empty() {
        let scale = dp.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let mut order: Vec<usize> = (0..params.len()).collect();
        order.sort_by(|&a, &b| dp[b].abs().total_cmp(&dp[a].abs()));
        let mut picks: Vec<usize> = order.iter().take(tol.max_params / 2).copied().collect();
        while picks.len() < tol.max_params.min(params.len()) {
            let i = (rng.next_u64() % params.len() as u64) as usize;
            if !picks.contains(&i) {
                picks.push(i);
            }
        }
        for i in picks {
            let f = |d: f32| {
                let mut p = params.to_vec();
                p[i] += d;
                loss(&p, x)
            };
            probe("param", i, dp[i], scale, &f);
        }
    }
    if !dx.is_empty() {
        if dx.len() != x.len() {
            return Err(format!("{name}: input gradient has {} values, expected {}", dx.len(), x.len()));
        }
        let scale = dx.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for i in 0..x.len() {
            let f = |d: f32| {
                let mut xx = x.to_vec();
                xx[i] += d;
                loss(params, &xx)
            };
            probe("input", i, dx[i], scale, &f);
        }
    }
    let probes = report.checked + report.skipped_kinks;
    if report.skipped_kinks * 4 > probes {
        failures
            .push(format!("{} of {probes} probes sat on kinks: the check is not informative", report.skipped_kinks));
    }
    if report.checked == 0 {
        failures.push("nothing was checked".into());
    }
    if failures.is_empty() {
        Ok(report)
    } else {
        Err(format!("{name}: {} mismatches:\n  {}", failures.len(), failures.join("\n  ")))
    }
}
