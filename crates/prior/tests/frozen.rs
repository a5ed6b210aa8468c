//! The frozen prior: file round trip and its queries on fields with known answers.

use geom::{Aabb, Normalization};
use glam::DVec3;
use prior::{FieldConfig, Prior, RadianceField, Segment};

fn field_with_constant_density(sum_feature: f32) -> RadianceField {
    let cfg = FieldConfig {
        resolution: [8, 8, 8],
        density_components: 2,
        appearance_components: 2,
        mlp_hidden: 16,
        ..FieldConfig::default()
    };
    let mut f = RadianceField::new(cfg, Aabb::new(DVec3::splat(-1.0), DVec3::splat(1.0)), 5);
    // Every plane and line value a: each of the 3·C features is a², their sum 3·C·a².
    let a = (sum_feature / 6.0).sqrt();
    f.density.params.iter_mut().for_each(|p| *p = a);
    // No appearance features: the colour depends on the view direction only.
    f.appearance.params.iter_mut().for_each(|p| *p = 0.0);
    f
}

#[test]
fn save_load_gives_the_same_answers() {
    let f = field_with_constant_density(10.5);
    let n = Normalization { center: DVec3::new(1.0, 2.0, 0.5), scale: 0.3 };
    let p = Prior::new(f, 0.004, n);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prior.safetensors");
    p.save(&path).unwrap();
    let q = Prior::load(&path).unwrap();
    assert_eq!(q.step, 0.004);
    assert_eq!(q.normalization, n);
    let x = [0.1f32, -0.2, 0.3, 0.5, 0.5, -0.5];
    let d = [0.0f32, 0.0, 1.0, 1.0, 0.0, 0.0];
    assert_eq!(p.density(&x), q.density(&x));
    assert_eq!(p.color(&x, &d), q.color(&x, &d));
    // A truncated file is an error naming it.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = Prior::load(&path).unwrap_err().to_string();
    assert!(e.contains("prior.safetensors"), "{e}");
}

#[test]
fn segment_rendering_matches_constant_density_transmittance() {
    let f = field_with_constant_density(10.5);
    let p = Prior::new(f, 0.004, Normalization::IDENTITY);
    let x = [0.0f32, 0.0, 0.0];
    let sigma = p.density(&x)[0];
    let want_sigma = (0.5f32).exp().ln_1p(); // softplus(10.5 − 10)
    assert!((sigma - want_sigma).abs() < 1e-4, "σ = {sigma}, want {want_sigma}");
    let dir = [0.0f32, 0.0, 1.0];
    let c = p.color(&x, &dir);
    let segs = [Segment { origin: [0.0, 0.0, -0.5], direction: dir, t0: 0.4, t1: 0.6 }];
    let (rgb, opacity) = p.render_segments(&segs, 64)[0];
    let want = 1.0 - (-sigma * 0.2 * p.field.config.distance_scale).exp();
    assert!((opacity - want).abs() < 1e-4, "opacity {opacity} vs {want}");
    for ch in 0..3 {
        assert!((rgb[ch] - c[ch] * want).abs() < 1e-4);
    }
    // Transmittance: the complement of the same opacity, whatever the segment's length
    // against the step; an empty segment lets everything through.
    for (t0, t1) in [(0.4f32, 0.6f32), (0.1, 0.1013), (0.0, 1.0)] {
        let seg = [Segment { origin: [0.0, 0.0, -0.5], direction: dir, t0, t1 }];
        let t = p.transmittance_segments(&seg)[0];
        let want = (-sigma * (t1 - t0) * p.field.config.distance_scale).exp();
        assert!((t - want).abs() < 1e-4 * want.max(1e-3), "[{t0}, {t1}]: {t} vs {want}");
    }
    let empty = [Segment { origin: [0.0; 3], direction: dir, t0: 0.3, t1: 0.3 }];
    assert_eq!(p.transmittance_segments(&empty), vec![1.0]);
    // Constant density has no variance on any plane; a varying one has some.
    let v = p.density_variance(&[0.1, 0.2, 0.3], &[0.0, 0.0, 1.0], 0.05, 8);
    assert!(v[0].abs() < 1e-8);
    let mut g = field_with_constant_density(10.5);
    let mut r = engine::encodings::Rng::new(3);
    g.density.params.iter_mut().for_each(|q| *q += r.range(-0.5, 0.5));
    let pv = Prior::new(g, 0.004, Normalization::IDENTITY);
    assert!(pv.density_variance(&[0.1, 0.2, 0.3], &[0.0, 0.0, 1.0], 0.2, 8)[0] > 1e-4);
}
