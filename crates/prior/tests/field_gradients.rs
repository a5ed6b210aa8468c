//! The radiance field's backward pass (density softplus, both VM tensors, the appearance
//! basis, the feature and view encodings, the colour MLP and its sigmoid) against central
//! finite differences, through the engine's harness. Inputs: all parameters; outputs: σ and
//! rgb of a few samples.

use engine::encodings::Rng;
use engine::gradcheck::{check, Tolerance};
use geom::Aabb;
use glam::DVec3;
use prior::field::FieldWorkspace;
use prior::{FieldConfig, RadianceField, Samples};
use std::cell::RefCell;

fn small_field() -> RadianceField {
    let cfg = FieldConfig {
        resolution: [5, 6, 7],
        density_components: 2,
        appearance_components: 3,
        app_features: 4,
        mlp_hidden: 8,
        density_shift: -1.0,
        init_scale: 0.5,
        ..FieldConfig::default()
    };
    RadianceField::new(cfg, Aabb::new(DVec3::new(-1.0, -0.8, -0.5), DVec3::new(1.0, 0.9, 0.7)), 3)
}

/// Parameters in one vector: density, appearance, basis, MLP.
fn pack(f: &RadianceField) -> Vec<f32> {
    [f.density.params.as_slice(), &f.appearance.params, &f.basis, &f.mlp.params].concat()
}

fn unpack(f: &mut RadianceField, p: &[f32]) {
    let (a, rest) = p.split_at(f.density.params.len());
    let (b, rest) = rest.split_at(f.appearance.params.len());
    let (c, d) = rest.split_at(f.basis.len());
    f.density.params.copy_from_slice(a);
    f.appearance.params.copy_from_slice(b);
    f.basis.copy_from_slice(c);
    f.mlp.params.copy_from_slice(d);
}

#[test]
fn field_backward_matches_finite_differences() {
    let field = RefCell::new(small_field());
    let n = 5;
    let mut r = Rng::new(7);
    let pos: Vec<f32> = (0..n).flat_map(|_| [r.range(-0.9, 0.9), r.range(-0.7, 0.8), r.range(-0.4, 0.6)]).collect();
    let dirs: Vec<f32> = (0..n)
        .flat_map(|_| {
            let v = [r.normal(), r.normal(), r.normal()];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / l, v[1] / l, v[2] / l]
        })
        .collect();
    let params = pack(&field.borrow());
    let eval = |p: &[f32], _: &[f32]| {
        let mut f = field.borrow_mut();
        unpack(&mut f, p);
        let w = f.mlp.effective_weights();
        let mut ws = FieldWorkspace::default();
        f.forward(&w, Samples { positions: &pos, directions: &dirs }, &mut ws);
        [ws.sigma(), ws.rgb()].concat()
    };
    let analytic = |p: &[f32], _: &[f32], d: &[f32]| {
        let mut f = field.borrow_mut();
        unpack(&mut f, p);
        let w = f.mlp.effective_weights();
        let mut ws = FieldWorkspace::default();
        f.forward(&w, Samples { positions: &pos, directions: &dirs }, &mut ws);
        let mut g = f.zero_grads();
        let c = &f.config;
        let mut dd = vec![0.0; n * 3 * c.density_components];
        let mut da = vec![0.0; n * 3 * c.appearance_components];
        f.backward(&w, &d[..n], &d[n..], &mut ws, &mut g, &mut dd, &mut da);
        f.backward_tables(ws.unit_positions(), &dd, &da, &mut g);
        let mlp = f.mlp.param_gradient(&g.mlp);
        ([g.density, g.appearance, g.basis, mlp].concat(), vec![])
    };
    let tol = Tolerance { max_params: 96, ..Tolerance::default() };
    check("radiance field", &params, &[], eval, analytic, tol).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn density_alpha_and_forward_agree() {
    let f = small_field();
    let pos = [0.1f32, 0.2, 0.0, -0.5, 0.3, 0.4, 5.0, 0.0, 0.0];
    let dirs = [0.0f32, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0];
    let mut sigma = [0.0; 3];
    f.density_at(&pos, &mut sigma);
    let mut ws = FieldWorkspace::default();
    f.forward(&f.mlp.effective_weights(), Samples { positions: &pos, directions: &dirs }, &mut ws);
    for (a, b) in sigma.iter().zip(ws.sigma()) {
        assert!((a - b).abs() < 1e-6);
    }
    assert_eq!(sigma[2], 0.0, "outside the box the density is zero");
    let mut alpha = [0.0; 3];
    f.alpha_at(&pos, 0.01, &mut alpha);
    for (a, s) in alpha.iter().zip(&sigma) {
        assert!((a - (1.0 - (-s * 0.01 * 25.0).exp())).abs() < 1e-6);
    }
    assert!(ws.rgb().iter().all(|c| (0.0..=1.0).contains(c)));
}
