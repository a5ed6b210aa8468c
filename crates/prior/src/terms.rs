//! Per-ray terms of the prior's training beside the colour loss (the random or learned
//! background is composited by `render::environment::composite`), as small functions with
//! their gradients (checked against finite differences in `tests/terms.rs`).

/// Depth supervision: `weight`·|D − t| summed over the rays with a target t, and its
/// gradient with respect to each ray's rendered depth D (zero for rays without one).
pub fn depth_l1(depth: &[f32], targets: &[Option<f32>], weight: f32) -> (f64, Vec<f32>) {
    let mut loss = 0.0f64;
    let grad = depth
        .iter()
        .enumerate()
        .map(|(r, d)| match targets.get(r).copied().flatten() {
            Some(t) => {
                loss += (weight * (d - t).abs()) as f64;
                weight * (d - t).signum()
            }
            None => 0.0,
        })
        .collect();
    (loss, grad)
}

/// Free space ahead of a surface the photographs pin: the opacity a ray gathers before its
/// cut (the plane sweep's depth for its pixel, less a margin), 1 − T there.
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
