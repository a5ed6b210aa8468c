//! Rays drawn from a decoded synthetic scene agree with the scene's images and with geom's
//! pixel-centre rays mapped into the normalised frame.

use render::{RayBatch, RaySampler, RenderError, Rng};

fn scene() -> data::Scene {
    let cfg = synth::SynthConfig { views: 10, width: 24, height: 16, ..synth::SynthConfig::room() };
    synth::generate(&cfg).to_scene()
}

/// Every ray of `batch` against the scene it came from.
fn assert_matches_scene(scene: &data::Scene, batch: &RayBatch) {
    for i in 0..batch.len() {
        let f = batch.frames[i] as usize;
        let [col, row] = batch.pixels[i];
        let frame = &scene.frames[f];
        assert_eq!(batch.color(i), scene.images[f].get(col, row), "ray {i}: target colour");
        let ray = geom::pixel_center_ray(&frame.intrinsics, &frame.pose, col, row);
        let o = scene.normalization.to_normalized(ray.origin);
        let (bo, bd) = (batch.origin(i), batch.direction(i));
        for (k, (a, b)) in [o.x, o.y, o.z].iter().zip(bo).enumerate() {
            assert!((*a as f32 - b).abs() < 1e-5, "ray {i}: origin[{k}] {b} vs {a}");
        }
        for (k, (a, b)) in [ray.direction.x, ray.direction.y, ray.direction.z].iter().zip(bd).enumerate() {
            assert!((*a as f32 - b).abs() < 1e-5, "ray {i}: direction[{k}] {b} vs {a}");
        }
        let len: f32 = bd.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((len - 1.0).abs() < 1e-6);
        assert!((batch.z_scales[i] - ray.z_scale as f32).abs() < 1e-6);
    }
}

#[test]
fn sampled_rays_match_images_and_pixel_rays() {
    let scene = scene();
    let sampler = RaySampler::new(&scene).unwrap();
    assert_eq!(sampler.train_frames(), scene.train_indices().as_slice());
    let batch = sampler.sample(2000, &mut Rng::new(5));
    assert_eq!(batch.len(), 2000);
    assert_matches_scene(&scene, &batch);
    // Only training frames, and every training frame gets drawn.
    let train = scene.train_indices();
    assert!(batch.frames.iter().all(|f| train.contains(&(*f as usize))));
    for f in &train {
        assert!(batch.frames.contains(&(*f as u32)), "frame {f} never drawn");
    }
    // Deterministic for a seed, different for another.
    assert_eq!(batch, sampler.sample(2000, &mut Rng::new(5)));
    assert_ne!(batch.pixels, sampler.sample(2000, &mut Rng::new(6)).pixels);
}

#[test]
fn frame_rays_are_row_major_and_cover_held_out_frames() {
    let scene = scene();
    let sampler = RaySampler::new(&scene).unwrap();
    let held = scene.heldout[0];
    let batch = sampler.frame_rays(held).unwrap();
    let (w, h) = (scene.frames[held].intrinsics.width, scene.frames[held].intrinsics.height);
    assert_eq!(batch.len(), (w * h) as usize);
    for (i, p) in batch.pixels.iter().enumerate() {
        assert_eq!(*p, [i as u32 % w, i as u32 / w]);
    }
    assert!(batch.frames.iter().all(|&f| f as usize == held));
    assert_matches_scene(&scene, &batch);
    // The colours of a whole frame are the image, value for value.
    let img: Vec<f32> = scene.images[held].data.iter().map(|&v| v as f32 / 255.0).collect();
    assert_eq!(batch.colors, img);
    assert!(matches!(sampler.frame_rays(99), Err(RenderError::FrameOutOfRange { index: 99, .. })));
}

#[test]
fn binned_frame_rays_pass_through_block_centres_with_block_mean_colours() {
    let scene = scene();
    let sampler = RaySampler::new(&scene).unwrap();
    let held = scene.heldout[0];
    let full = sampler.frame_rays(held).unwrap();
    let w = scene.frames[held].intrinsics.width;
    // 24 × 16 in blocks of 5: 4 × 3 blocks, the rest cropped.
    let binned = sampler.frame_rays_binned(held, 5).unwrap();
    assert_eq!(binned.len(), 12);
    for (i, &[col, row]) in binned.pixels.iter().enumerate() {
        let (bc, br) = (i as u32 % 4, i as u32 / 4);
        // An odd block's centre is its middle pixel's centre: the same ray as that pixel's.
        assert_eq!([col, row], [5 * bc + 2, 5 * br + 2]);
        let j = (row * w + col) as usize;
        for k in 0..3 {
            assert!((binned.origin(i)[k] - full.origin(j)[k]).abs() < 1e-6);
            assert!((binned.direction(i)[k] - full.direction(j)[k]).abs() < 1e-6);
        }
        let mut mean = [0.0f32; 3];
        for y in 5 * br..5 * br + 5 {
            for x in 5 * bc..5 * bc + 5 {
                let c = scene.images[held].get(x, y);
                (0..3).for_each(|k| mean[k] += c[k] / 25.0);
            }
        }
        for k in 0..3 {
            assert!((binned.color(i)[k] - mean[k]).abs() < 1e-5, "block {i}: colour");
        }
    }
    assert_eq!(sampler.frame_rays_binned(held, 1).unwrap(), full);
}

#[test]
fn patches_are_strided_squares_inside_training_frames() {
    let scene = scene();
    let sampler = RaySampler::new(&scene).unwrap();
    let batch = sampler.sample_patches(50, 3, 4, &mut Rng::new(9)).unwrap();
    assert_eq!(batch.len(), 50 * 9);
    assert_matches_scene(&scene, &batch);
    for p in batch.pixels.chunks(9).zip(batch.frames.chunks(9)) {
        let (px, fr) = p;
        assert!(fr.iter().all(|&f| f == fr[0]) && scene.train_indices().contains(&(fr[0] as usize)));
        for (k, q) in px.iter().enumerate() {
            assert_eq!(*q, [px[0][0] + 4 * (k as u32 % 3), px[0][1] + 4 * (k as u32 / 3)]);
        }
    }
    // A patch wider than the images is an error, not a panic.
    assert!(matches!(sampler.sample_patches(1, 5, 5, &mut Rng::new(0)), Err(RenderError::PatchTooLarge { .. })));
    let rays = sampler.rays_at(1, &[[0, 0], [23, 15]]).unwrap();
    assert_matches_scene(&scene, &rays);
    assert!(matches!(sampler.rays_at(1, &[[24, 0]]), Err(RenderError::PixelOutOfRange { .. })));
}

#[test]
fn undecoded_or_inconsistent_scenes_are_rejected() {
    let mut scene = scene();
    scene.images[3].width += 1;
    assert!(matches!(RaySampler::new(&scene), Err(RenderError::ImageSizeMismatch { index: 3, .. })));
    scene.images.clear();
    assert!(matches!(RaySampler::new(&scene), Err(RenderError::NotDecoded { .. })));
    let mut scene = self::scene();
    scene.heldout = (0..scene.frames.len()).collect();
    assert!(matches!(RaySampler::new(&scene), Err(RenderError::NoTrainingFrames { .. })));
}

// Distorted cameras: the directions still match geom's (which undistorts by Newton).
#[test]
fn distorted_cameras_match_geom() {
    let mut scene = scene();
    for f in &mut scene.frames {
        f.intrinsics.distortion = geom::Distortion { k1: -0.2, k2: 0.05, p1: 1e-3, p2: -2e-3, k3: 0.0 };
    }
    let sampler = RaySampler::new(&scene).unwrap();
    assert_matches_scene(&scene, &sampler.sample(500, &mut Rng::new(1)));
}
