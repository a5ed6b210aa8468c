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

/// A field in [−1, 1]³ (vertices every 0.1) whose density is `sigma` where z lies in
/// [z0, z1] and 0 elsewhere (one VM component: a constant XY plane times a Z line).
fn field_with_slab(sigma: f32, z0: f32, z1: f32) -> RadianceField {
    field_with_slab_at(21, sigma, z0, z1, 1.0)
}

/// [`field_with_slab`] on `n` vertices per axis, the slab covering x < `x_max` only.
fn field_with_slab_at(n: usize, sigma: f32, z0: f32, z1: f32, x_max: f32) -> RadianceField {
    let cfg = FieldConfig {
        resolution: [n, n, n],
        density_components: 1,
        appearance_components: 1,
        mlp_hidden: 16,
        ..FieldConfig::default()
    };
    let mut f = RadianceField::new(cfg, Aabb::new(DVec3::splat(-1.0), DVec3::splat(1.0)), 3);
    f.density.params.iter_mut().for_each(|p| *p = 0.0);
    f.appearance.params.iter_mut().for_each(|p| *p = 0.0);
    let (p0, l0) = (f.density.plane_offset(0), f.density.line_offset(0));
    let at = |k: usize| -1.0 + 2.0 * k as f32 / (n - 1) as f32;
    for y in 0..n {
        for x in (0..n).filter(|&x| at(x) < x_max) {
            f.density.params[p0 + y * n + x] = 1.0;
        }
    }
    for k in (0..n).filter(|&k| at(k) >= z0 - 1e-4 && at(k) <= z1 + 1e-4) {
        f.density.params[l0 + k] = sigma;
    }
    f
}

#[test]
fn opacity_profiles_follow_the_closed_form() {
    // Constant density σ along the whole segment: opacity 1 − exp(−σ t · scale) at t.
    let f = field_with_constant_density(2.0);
    let scale = f.config.distance_scale;
    let p = Prior::new(f, 0.002, Normalization::IDENTITY);
    let sigma = p.density(&[0.0, 0.0, 0.0])[0];
    let seg = Segment { origin: [0.0, 0.0, -0.9], direction: [0.0, 0.0, 1.0], t0: 0.0, t1: 1.8 };
    let prof = p.opacity_profiles(&[seg])[0];
    let at = |level: f32| -(1.0 - level).ln() / (sigma * scale);
    assert!((prof.opacity - (1.0 - (-sigma * scale * 1.8).exp())).abs() < 1e-4, "{prof:?}");
    for (got, level) in [(prof.t10, 0.1), (prof.t50, 0.5), (prof.t90, 0.9)] {
        match got {
            Some(t) if at(level) <= 1.8 => {
                assert!((t - at(level)).abs() <= 0.0021, "level {level}: {t} vs {}", at(level))
            }
            None => assert!(at(level) > 1.8, "level {level} is reached at {}", at(level)),
            Some(t) => panic!("level {level} reported at {t}, beyond the segment"),
        }
    }
}

#[test]
fn the_survey_tells_a_wall_from_a_haze_and_from_an_empty_box() {
    // Cameras below the box's middle looking up +z at whatever is there.
    let k = geom::Intrinsics::from_fov_x(40f64.to_radians(), 32, 24);
    let views: Vec<(geom::Intrinsics, geom::Pose)> = (0..4)
        .map(|i| {
            let eye = DVec3::new(-0.3 + 0.2 * i as f64, 0.0, -0.8);
            (k, geom::Pose::look_at(eye, eye + DVec3::Z, DVec3::Y).unwrap())
        })
        .collect();
    let survey = |f: RadianceField| {
        let p = Prior::new(f, 0.005, Normalization::IDENTITY);
        prior::survey::survey_views(&p, &views, 2000, 1).unwrap()
    };
    // An opaque wall 0.2 thick at z ∈ [0.5, 0.7]: every ray stopped, within the slab.
    let wall = survey(field_with_slab(30.0, 0.5, 0.7));
    assert!(wall.fills_view() && wall.sharp(), "{wall}");
    assert!(wall.coverage > 0.99 && wall.rise.unwrap() < 0.2 / 12f64.sqrt(), "{wall}");
    // A faint haze through the whole box (σ ≈ 0.07: opacity 0.95 over the box's height):
    // stopped, but not sharply.
    let haze = survey(field_with_constant_density(7.3));
    assert!(haze.fills_view() && !haze.sharp(), "{haze}");
    // Nothing: no ray stopped, no rise to measure.
    let empty = survey(field_with_slab(0.0, 0.5, 0.7));
    assert!(empty.coverage == 0.0 && empty.rise.is_none() && !empty.sharp(), "{empty}");
    assert!(empty.to_string().contains("too few"), "{empty}");
    // A wall only over half the view: half the rays stopped.
    let half = field_with_slab_at(21, 30.0, 0.5, 0.7, 0.05);
    let half = survey(half);
    assert!(!half.fills_view() && (0.2..0.8).contains(&half.coverage) && half.sharp(), "{half}");
    // It stands inside the box: none of the rays it stops ends at the box's faces.
    assert!(half.at_faces < 0.01 && !half.runs_to_faces() && !half.scene_around_cameras(), "{half}");
    // The same half wall at the box's top face, z ∈ [0.975, 1] (a ground the box cuts,
    // seen from below; vertices every 0.025, so that it is thinner than the faces' band):
    // as many rays stopped, every one at the faces.
    let top = field_with_slab_at(81, 30.0, 0.975, 1.0, 0.05);
    let top = survey(top);
    assert!(!top.fills_view() && (0.2..0.8).contains(&top.coverage), "{top}");
    assert!(top.at_faces > 0.99 && top.runs_to_faces() && top.scene_around_cameras(), "{top}");
    assert!(wall.at_faces < 0.01 && wall.scene_around_cameras(), "{wall}");
    // Just outside the faces' band (0.02 of the diagonal, 0.069 here): not at the faces.
    let below = survey(field_with_slab_at(81, 30.0, 0.85, 0.875, 0.05));
    assert!(below.coverage > 0.2 && below.at_faces < 0.01 && !below.runs_to_faces(), "{below}");
    // Only the face a ray leaves by counts: a slab flush with the box's bottom face, seen
    // from outside below (the rays enter through it, as on an object filling a box fitted
    // to it) is not at the faces; seen from above, through the box, it is (a ground).
    let outside = |z: f64, look: DVec3| -> Vec<(geom::Intrinsics, geom::Pose)> {
        (0..4)
            .map(|i| {
                let eye = DVec3::new(-0.3 + 0.2 * i as f64, 0.0, z);
                (k, geom::Pose::look_at(eye, eye + look, DVec3::Y).unwrap())
            })
            .collect()
    };
    let floor = || Prior::new(field_with_slab_at(81, 30.0, -1.0, -0.975, 0.05), 0.005, Normalization::IDENTITY);
    let from_below = prior::survey::survey_views(&floor(), &outside(-1.5, DVec3::Z), 2000, 1).unwrap();
    let from_above = prior::survey::survey_views(&floor(), &outside(1.5, -DVec3::Z), 2000, 1).unwrap();
    assert!(from_below.coverage > 0.2 && from_below.at_faces < 0.01, "{from_below}");
    assert!(from_above.coverage > 0.2 && from_above.at_faces > 0.99 && from_above.runs_to_faces(), "{from_above}");
}

/// A prior is refused for a capture it was not trained on, or in another normalised frame;
/// its own scene, at another downscale or held-out split, is fine.
#[test]
fn a_prior_is_refused_for_another_capture() {
    let mut cfg = synth::SynthConfig::room();
    (cfg.views, cfg.width, cfg.height) = (6, 32, 24);
    let scene = synth::generate(&cfg).to_scene();
    let mut p = Prior::new(field_with_constant_density(1.0), 0.004, scene.normalization);
    p.capture = Some(scene.capture_id());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prior.safetensors");
    p.save(&path).unwrap();
    let p = Prior::load(&path).unwrap();
    assert_eq!(p.capture.as_deref(), Some(scene.capture_id().as_str()));
    let mut same = scene.clone();
    same.heldout = vec![1, 3];
    assert!(p.check_scene(&same).is_ok());
    let other = synth::generate(&synth::SynthConfig { seed: 9, ..cfg }).to_scene();
    let err = p.check_scene(&other).unwrap_err();
    assert!(err.contains("another capture") && err.contains("6 cameras"), "{err}");
    let mut moved = scene.clone();
    moved.normalization.scale *= 1.5;
    assert!(p.check_scene(&moved).unwrap_err().contains("normalised frame"));
}

#[test]
fn a_prior_file_with_a_box_or_frame_that_cannot_be_is_refused_naming_it() {
    let p = Prior::new(field_with_constant_density(1.0), 0.004, Normalization { center: DVec3::ZERO, scale: 0.5 });
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prior.safetensors");
    p.save(&path).unwrap();
    for (key, value, expect) in [
        ("bbox", r#"{"min":[0.0,0.0,0.0],"max":[0.0,1.0,1.0]}"#, "no volume"),
        ("bbox", r#"{"min":[1.0,1.0,1.0],"max":[-1.0,-1.0,-1.0]}"#, "no volume"),
        ("bbox", r#"{"min":[null,0.0,0.0],"max":[1.0,1.0,1.0]}"#, "bbox"),
        ("bbox", r#"{"min":[-1e309,0.0,0.0],"max":[1.0,1.0,1.0]}"#, "bbox"),
        ("normalization", r#"{"center":[0.0,0.0,0.0],"scale":0.0}"#, "scale above 0"),
        ("normalization", r#"{"center":[0.0,0.0,0.0],"scale":-2.0}"#, "scale above 0"),
        ("normalization", r#"{"center":[null,0.0,0.0],"scale":1.0}"#, "normalization"),
        ("step", "0", "step"),
        ("step", "NaN", "step"),
    ] {
        let mut t = engine::checkpoint::Tensors::load(&path).unwrap();
        t.metadata.insert(key.into(), value.into());
        let bad = dir.path().join("bad.safetensors");
        t.save(&bad).unwrap();
        let e = Prior::load(&bad).err().unwrap_or_else(|| panic!("{key} = {value} was accepted")).to_string();
        assert!(e.contains("bad.safetensors") && e.contains(expect), "{key} = {value}: {e}");
    }
}
