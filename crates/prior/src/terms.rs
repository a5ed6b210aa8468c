//! Per-ray terms of the prior's training beside the colour loss (the random or learned
//! background is composited by `render::environment::composite`), as small functions with
//! their gradients (checked against finite differences in `tests/terms.rs`).

/// Depth supervision: `weight`·|D − t| summed over the rays with a target t, and its
/// gradient with respect to each ray's rendered depth D (zero for rays without one).
pub fn depth_l1(depth: &[f32], targets: &[Option<f32>], weight: f32) -> (f64, Vec<f32>) {
    depth_l1_beyond(depth, targets, 0.0, weight)
}

/// [`depth_l1`] with a dead band: per ray with a target, `weight`·max(|d − t| − `band`, 0),
/// no pull while the rendered depth is within `band` of the target. Returns the summed
/// loss and the gradient with respect to each rendered depth.
pub fn depth_l1_beyond(depth: &[f32], targets: &[Option<f32>], band: f32, weight: f32) -> (f64, Vec<f32>) {
    let mut loss = 0.0f64;
    let grad = depth
        .iter()
        .enumerate()
        .map(|(r, d)| match targets.get(r).copied().flatten() {
            Some(t) if band == 0.0 || (d - t).abs() > band => {
                loss += (weight * ((d - t).abs() - band)) as f64;
                weight * (d - t).signum()
            }
            _ => 0.0,
        })
        .collect();
    (loss, grad)
}

/// Free space ahead of a surface the photographs pin: per ray, `weight`·Σ wᵢ over the
/// samples lying more than `margin` before the ray's largest weight, i.e. the opacity the
/// ray gathers before it reaches its surface (1 − T at the cut). Its gradient with respect
/// to each weight (`weight` ahead of the cut, 0 elsewhere; the position of the largest
/// weight is held constant) is added to `d_w`. Rays with `on[r]` false are skipped (`on`
/// empty: every ray), and so are rays whose largest weight is below `min_peak` (a surface
/// not yet settled). Returns the summed loss.
pub fn free_space_ahead(
    offsets: &[u32],
    t: &[f32],
    weights: &[f32],
    (margin, min_peak): (f32, f32),
    weight: f32,
    on: &[bool],
    d_w: &mut [f32],
) -> f64 {
    let mut loss = 0.0f64;
    for r in 0..offsets.len().saturating_sub(1) {
        if !on.is_empty() && !on[r] {
            continue;
        }
        let (a, b) = (offsets[r] as usize, offsets[r + 1] as usize);
        let Some(peak) = (a..b).max_by(|&i, &j| weights[i].total_cmp(&weights[j])) else {
            continue;
        };
        if weights[peak] < min_peak {
            continue;
        }
        loss += carve(&t[a..b], &weights[a..b], t[peak] - margin, weight, &mut d_w[a..b]);
    }
    loss
}

/// The free-space term with a given cut per ray (`cuts[r]`, a ray parameter; NaN: the ray
/// is skipped): `weight`·Σ wᵢ over the samples before it, with its gradient added to
/// `d_w`. Returns the summed loss.
pub fn free_space_before(
    offsets: &[u32],
    t: &[f32],
    weights: &[f32],
    cuts: &[f32],
    weight: f32,
    d_w: &mut [f32],
) -> f64 {
    let mut loss = 0.0f64;
    for (r, &cut) in cuts.iter().enumerate().take(offsets.len().saturating_sub(1)) {
        if cut.is_nan() {
            continue;
        }
        let (a, b) = (offsets[r] as usize, offsets[r + 1] as usize);
        loss += carve(&t[a..b], &weights[a..b], cut, weight, &mut d_w[a..b]);
    }
    loss
}

/// One ray's samples (in order of t) before `cut`: their weighted opacity and gradient.
fn carve(t: &[f32], weights: &[f32], cut: f32, weight: f32, d_w: &mut [f32]) -> f64 {
    let mut loss = 0.0f64;
    for i in 0..t.len() {
        if t[i] >= cut {
            break;
        }
        loss += (weight * weights[i]) as f64;
        d_w[i] += weight;
    }
    loss
}
