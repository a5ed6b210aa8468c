//! The prior's extra training terms (learned background, depth supervision, free space
//! ahead of the surface) chained with the volume rendering, against central finite
//! differences.

use engine::gradcheck::{check, Tolerance};
use prior::terms::{depth_l1, free_space_before, Protected};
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

#[test]
fn free_space_before_the_cut_matches_finite_differences() {
    // Three rays of haze in front of one clear peak each; the third ray has no cut.
    let mut rng = Rng::new(5);
    let counts = [10u32, 7, 5];
    let peaks = [7usize, 4, 2];
    let mut offsets = vec![0u32];
    let (mut t, mut deltas, mut sigma) = (Vec::new(), Vec::new(), Vec::new());
    for (c, p) in counts.iter().zip(peaks) {
        let mut tt = rng.range(0.05, 0.1);
        for i in 0..*c as usize {
            t.push(tt);
            deltas.push(0.05);
            sigma.push(if i == p { 40.0 } else { rng.range(0.1, 0.8) });
            tt += 0.05;
        }
        offsets.push(offsets[offsets.len() - 1] + c);
    }
    let m = t.len();
    let colors = vec![0.5f32; 3 * m];
    let opts = RenderOptions { background: [0.0; 3], termination: 0.0 };
    let (margin, weight) = (0.12f32, 0.3f32);
    let cut = |r: usize| t[offsets[r] as usize + peaks[r]] - margin;
    let cuts = [cut(0), cut(1), f32::NAN];
    let eval = |s: &[f32], _c: &[f32]| {
        let out = render_density(&offsets, &t, &deltas, s, &colors, &opts);
        (0..3)
            .map(|r| {
                let mut one = [f32::NAN; 3];
                one[r] = cuts[r];
                free_space_before(&offsets, &t, &out.weights, &one, &[], weight, &mut vec![0.0; m]) as f32
            })
            .collect::<Vec<f32>>()
    };
    let report = check(
        "free space before the cut",
        &sigma,
        &colors,
        eval,
        |s, c, r| {
            let out = render_density(&offsets, &t, &deltas, s, c, &opts);
            let mut d_w = vec![0.0f32; m];
            let mut scaled = vec![0.0f32; m];
            free_space_before(&offsets, &t, &out.weights, &cuts, &[], weight, &mut d_w);
            for ray in 0..3 {
                for i in offsets[ray] as usize..offsets[ray + 1] as usize {
                    scaled[i] = d_w[i] * r[ray];
                }
            }
            let rg = RenderGrads { color: None, opacity: None, depth: None, weights: Some(&scaled) };
            let sg = render_density_backward(&offsets, &t, &deltas, s, c, &opts, &rg);
            (sg.opacity, vec![0.0; c.len()])
        },
        Tolerance { max_params: m, ..Default::default() },
    )
    .unwrap();
    assert!(report.checked >= m);
    // The loss is the opacity gathered ahead of the cut: zero with nothing there, and the
    // samples at or behind the cut, and the ray without one, get no gradient.
    let out = render_density(&offsets, &t, &deltas, &sigma, &colors, &opts);
    let mut d_w = vec![0.0f32; m];
    let loss = free_space_before(&offsets, &t, &out.weights, &cuts, &[], 1.0, &mut d_w);
    let ahead: f64 = (0..2)
        .map(|r| {
            let (a, p) = (offsets[r] as usize, offsets[r] as usize + peaks[r]);
            (a..p).filter(|&i| t[i] < t[p] - margin).map(|i| out.weights[i] as f64).sum::<f64>()
        })
        .sum();
    assert!((loss - ahead).abs() < 1e-6 && loss > 0.0, "{loss} vs {ahead}");
    let first_behind = offsets[0] as usize + peaks[0] - 2; // t = t_peak − 0.10 ≥ the cut
    assert_eq!(d_w[first_behind], 0.0);
    assert_eq!(d_w[offsets[0] as usize], 1.0);
    assert!(d_w[offsets[2] as usize..].iter().all(|g| *g == 0.0), "no cut, no carving");
    let empty = vec![0.0f32; m];
    assert_eq!(free_space_before(&offsets, &t, &empty, &cuts, &[], 1.0, &mut vec![0.0; m]), 0.0);
    // A protected sample ahead of the cut is spared: no loss and no gradient.
    let mut protected = vec![false; m];
    protected[offsets[0] as usize] = true;
    let mut d_p = vec![0.0f32; m];
    let spared = free_space_before(&offsets, &t, &out.weights, &cuts, &protected, 1.0, &mut d_p);
    assert_eq!(d_p[offsets[0] as usize], 0.0);
    assert!((loss - spared - out.weights[offsets[0] as usize] as f64).abs() < 1e-6);
}

#[test]
fn protected_cells_cover_a_point_and_its_neighbours_and_survive_a_checkpoint() {
    let mut p = Protected::new([-1.0; 3], [1.0; 3], 0.1).unwrap();
    assert_eq!(p.share(), 0.0);
    p.insert([0.05, 0.05, 0.05]);
    // The point's cell (0..0.1) and its neighbours (−0.1..0.2) are spared, nothing beyond.
    let probe = [0.05f32, 0.05, 0.05, -0.09, 0.19, 0.0, 0.25, 0.05, 0.05, -0.15, 0.05, 0.05];
    assert_eq!(p.contains(&probe), vec![true, true, false, false]);
    assert!((p.share() - 27.0 / 8000.0).abs() < 1e-12);
    // Points outside the box protect nothing and are never protected.
    p.insert([3.0, 0.0, 0.0]);
    assert_eq!(p.contains(&[3.0, 0.0, 0.0, f32::NAN, 0.0, 0.0]), vec![false, false]);
    assert!((p.share() - 27.0 / 8000.0).abs() < 1e-12);
    // At a corner of the box only the neighbours inside it are set.
    p.insert([-0.99, -0.99, -0.99]);
    assert!((p.share() - 35.0 / 8000.0).abs() < 1e-12);
    let text = serde_json::to_string(&p).unwrap();
    assert_eq!(serde_json::from_str::<Protected>(&text).unwrap(), p);
}
