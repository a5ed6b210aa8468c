//! What the terms' finite-difference tests share: small scenes, a trainer on them with a
//! randomised grid, and one checker for the terms on SDF values at points.

use super::{PointGrads, SdfAt};
use crate::{Preset, SurfaceConfig, Trainer};
use data::Scene;
use render::Rng;

/// The built-in room seen from `views` cameras of `width` × `height` pixels.
pub fn room(views: usize, width: u32, height: u32) -> Scene {
    let mut sc = synth::SynthConfig::room();
    sc.views = views;
    sc.width = width;
    sc.height = height;
    synth::generate(&sc).to_scene()
}

/// A two-view 8 × 6 room: enough for a trainer whose terms are checked at points of the
/// test's own.
pub fn tiny_room() -> Scene {
    room(2, 8, 6)
}

/// A room of eight 24 × 18 views: enough for each frame to have source views, and for
/// rays of every frame to cross the initial sphere.
pub fn eight_view_room() -> Scene {
    room(8, 24, 18)
}

/// A trainer on `scene` with the indoor preset changed by `configure`, without a prior.
pub fn trainer<'a>(scene: &'a Scene, configure: impl FnOnce(&mut SurfaceConfig)) -> Trainer<'a> {
    let mut cfg = SurfaceConfig::preset(Preset::Indoor);
    configure(&mut cfg);
    Trainer::new(scene, cfg, None, 5).unwrap()
}

/// Random hash-grid parameters, so that every level of the field has structure.
pub fn randomise_grid(t: &mut Trainer, rng: &mut Rng) {
    for v in t.field.encoder.params_mut() {
        *v = 0.05 * (2.0 * rng.uniform() - 1.0);
    }
}

/// Checks a term on SDF values at points against central differences in the hash-grid
/// parameters and the SDF MLP's effective weights: `term(sdf)` gives the weighted loss and
/// the term's gradients (of that loss). The term must also move the field (some analytic
/// gradient above 1e-3), so that a zero backward cannot pass.
pub fn check_point_term(name: &str, t: &Trainer, h: f32, term: impl Fn(&SdfAt) -> (f32, PointGrads)) {
    let mut params = t.field.encoder.params().to_vec();
    let ng = params.len();
    params.extend(t.field.sdf_mlp.effective_weights());
    let cell = std::cell::RefCell::new(t.field.clone());
    let eval = |p: &[f32], _: &[f32]| {
        let mut field = cell.borrow_mut();
        field.encoder.params_mut().copy_from_slice(&p[..ng]);
        vec![term(&SdfAt { field: &field, w: &p[ng..], h }).0]
    };
    let analytic = |p: &[f32], _: &[f32], r: &[f32]| {
        let mut field = cell.borrow_mut();
        field.encoder.params_mut().copy_from_slice(&p[..ng]);
        let (_, g) = term(&SdfAt { field: &field, w: &p[ng..], h });
        let mut grad = vec![0.0f32; ng];
        field.grid_backward(&g.positions, &g.d_feat, &mut grad);
        grad.extend(g.g_mlp);
        (grad.iter().map(|v| v * r[0]).collect::<Vec<f32>>(), Vec::new())
    };
    let largest = analytic(&params, &[], &[1.0]).0.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(largest > 1e-3, "{name}: the term moves the field, largest gradient {largest}");
    let tol = engine::gradcheck::Tolerance { h: 1e-3, rtol: 5e-2, atol: 5e-3, max_params: 64 };
    let report = engine::gradcheck::check(name, &params, &[], eval, analytic, tol).unwrap();
    println!("{report:?}");
    assert!(report.checked >= 40, "{report:?}");
}
