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
