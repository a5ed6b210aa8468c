//! Per-ray terms of the prior's training beside the colour loss, as small functions with
//! their gradients (checked against finite differences in `tests/terms.rs`).

/// Composites a per-ray background `shift` (n × 3, added to the one the rendering used)
/// behind each ray: colour += (1 − opacity)·shift. Training against a random background
/// per ray leaves what a ray does not cover unexplainable, so closed rooms turn opaque.
pub fn shift_background(color: &mut [f32], opacity: &[f32], shift: &[f32]) {
    for (r, o) in opacity.iter().enumerate() {
        for k in 0..3 {
            color[r * 3 + k] += (1.0 - o) * shift[r * 3 + k];
        }
    }
}

/// ∂L/∂opacity of [`shift_background`] given ∂L/∂colour (of the shifted colour).
pub fn shift_background_backward(d_color: &[f32], shift: &[f32]) -> Vec<f32> {
    d_color.chunks(3).zip(shift.chunks(3)).map(|(d, s)| -(d[0] * s[0] + d[1] * s[1] + d[2] * s[2])).collect()
}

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
