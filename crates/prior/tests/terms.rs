//! The prior's extra training terms (random background, depth supervision) chained with
//! the volume rendering, against central finite differences.

use engine::gradcheck::{check, Tolerance};
use prior::terms::depth_l1;
use render::environment::{composite, composite_backward};
use render::volume::{render_density, render_density_backward, RenderGrads, RenderOptions};
use render::Rng;

#[test]
fn background_and_depth_terms_match_finite_differences() {
    let mut rng = Rng::new(21);
    let counts = [6u32, 4, 8];
    let mut offsets = vec![0u32];
    let (mut t, mut deltas) = (Vec::new(), Vec::new());
    for c in counts {
        let mut tt = rng.range(0.1, 0.3);
        for _ in 0..c {
            let d = rng.range(0.05, 0.2);
            t.push(tt);
            deltas.push(d);
            tt += d;
        }
        offsets.push(offsets[offsets.len() - 1] + c);
    }
    let (m, n) = (t.len(), counts.len());
    let sigma: Vec<f32> = (0..m).map(|_| rng.range(0.2, 2.0)).collect();
    let colors: Vec<f32> = (0..3 * m).map(|_| rng.range(0.0, 1.0)).collect();
    let bg: Vec<f32> = (0..3 * n).map(|_| rng.range(0.0, 1.0)).collect();
    // Targets away from the rendered depths (the L1 kink), one ray without any.
    let targets = [Some(0.05f32), None, Some(2.5)];
    let opts = RenderOptions { background: [0.2, 0.5, 0.9], termination: 0.0 };
    let eval = |s: &[f32], c: &[f32]| {
        let mut out = render_density(&offsets, &t, &deltas, s, c, &opts);
        composite(&mut out.color, &out.opacity, &bg, opts.background);
        let per_ray: Vec<f32> =
            (0..n).map(|r| depth_l1(&out.depth[r..r + 1], &targets[r..r + 1], 0.7).0 as f32).collect();
        [out.color, per_ray].concat()
    };
    let report = check(
        "prior terms",
        &sigma,
        &colors,
        eval,
        |s, c, r| {
            let out = render_density(&offsets, &t, &deltas, s, c, &opts);
            let d_color = &r[..3 * n];
            let (d_op, _) = composite_backward(d_color, &out.opacity, &bg, opts.background);
            let (_, g) = depth_l1(&out.depth, &targets, 0.7);
            let d_depth: Vec<f32> = g.iter().zip(&r[3 * n..]).map(|(a, b)| a * b).collect();
            let rg = RenderGrads { color: Some(d_color), opacity: Some(&d_op), depth: Some(&d_depth), weights: None };
            let sg = render_density_backward(&offsets, &t, &deltas, s, c, &opts, &rg);
            (sg.opacity, sg.color)
        },
        Tolerance { max_params: m, ..Default::default() },
    )
    .unwrap();
    assert!(report.checked >= m);
    let (l, g) = depth_l1(&[1.0, 2.0], &[Some(1.5), None], 2.0);
    assert_eq!((l, g), (1.0, vec![-2.0, 0.0]));
}
