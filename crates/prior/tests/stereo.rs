//! The plane sweep that gives the free-space term its cut (`prior::stereo`): on the
//! built-in room its depths agree with the true ones, and it answers nothing where it
//! cannot know — flat patches, and cameras too close together to triangulate.

use prior::stereo::Stereo;
use render::{Aabb32, RaySampler, Rng};

fn room(views: usize) -> data::Scene {
    let mut cfg = synth::SynthConfig::room();
    cfg.views = views;
    cfg.width = 160;
    cfg.height = 120;
    synth::generate(&cfg).to_scene()
}

/// For random textured training pixels: how many the sweep gives a depth, and the signed
/// errors (sweep − truth, ray parameters in normalised units) of those.
fn sweep(scene: &data::Scene, st: &Stereo, n: usize) -> (usize, Vec<f32>) {
    let sampler = RaySampler::new(scene).unwrap();
    let bbox = Aabb32::from_aabb(&scene.normalization.box_to_normalized(&scene.bounds));
    let rays = sampler.sample(n, &mut Rng::new(7));
    let truth = sampler.metric_depth_targets(&rays, rays.len());
    let (mut textured, mut errors) = (0, Vec::new());
    for r in 0..rays.len() {
        let (f, [c, row]) = (rays.frames[r] as usize, rays.pixels[r]);
        if scene.images[f].texture_std(c, row) < 0.01 {
            continue;
        }
        textured += 1;
        let (o, d) = (rays.origin(r), rays.direction(r));
        let (_, t_far) = render::ray_box(o, d, &bbox).unwrap();
        if let (Some(t), Some(Some(g))) = (st.depth(f, [c, row], o, d, t_far), truth.get(r)) {
            errors.push(t - g);
        }
    }
    (textured, errors)
}

#[test]
fn sweep_finds_the_true_depth_of_textured_pixels() {
    let scene = room(40);
    let st = Stereo::new(&scene, 0.8, 0.1);
    assert!(scene.train_indices().iter().all(|&f| st.sources(f).len() == prior::stereo::SOURCE_VIEWS));
    let (textured, errors) = sweep(&scene, &st, 3000);
    let mut abs: Vec<f32> = errors.iter().map(|e| e.abs()).collect();
    abs.sort_by(f32::total_cmp);
    let median = abs[abs.len() / 2];
    let within = abs.iter().filter(|e| **e < 0.15).count() as f32 / abs.len() as f32;
    let too_far = errors.iter().filter(|e| **e > 0.1).count() as f32 / abs.len() as f32;
    println!(
        "{} of {textured} textured pixels got a depth; median error {median:.4}, {:.1} % within 0.15, {:.1} % beyond the truth by > 0.1 (box diagonal {:.2})",
        abs.len(),
        100.0 * within,
        100.0 * too_far,
        scene.normalization.box_to_normalized(&scene.bounds).diagonal()
    );
    assert!(abs.len() * 20 > textured, "at least 5 % answered: {} of {textured}", abs.len());
    assert!(median < 0.04, "median error {median}");
    assert!(within > 0.85, "{within} within 0.15");
    assert!(too_far < 0.05, "{too_far} beyond the truth");
}

#[test]
fn sweep_answers_nothing_where_it_cannot_know() {
    // Flat photographs: no patch to match.
    let mut flat = room(12);
    for img in &mut flat.images {
        img.data.fill(128);
    }
    let st = Stereo::new(&flat, 0.8, 0.1);
    assert_eq!(sweep(&flat, &st, 500), (0, vec![]), "flat images are not textured");
    let (o, d) = ([0.0f32; 3], [0.0f32, 0.0, 1.0]);
    assert_eq!(st.depth(0, [80, 60], o, d, 1.0), None, "a flat patch has no depth");
    // The same photographs from (nearly) the same place: no parallax, so the score curve
    // is a ridge along the ray and no depth is unique.
    let mut still = room(12);
    let c0 = still.frames[0].pose;
    for f in &mut still.frames[1..] {
        f.pose = c0;
        f.pose.translation += glam::DVec3::splat(1e-6);
    }
    let first = still.images[0].clone();
    for img in &mut still.images[1..] {
        *img = first.clone();
    }
    let st = Stereo::new(&still, 0.8, 0.1);
    let (textured, errors) = sweep(&still, &st, 500);
    assert!(textured > 50, "{textured} textured pixels");
    assert!(errors.is_empty(), "{} depths from views without parallax", errors.len());
}
