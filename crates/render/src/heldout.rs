//! Which held-out views a stage's metrics are computed on, and at what size. Rendering
//! every held-out view at full size cost more than the training itself on the larger
//! captures (32 held-out frames of 640 × 480 against 400 steps of 2,048 rays), so the
//! metrics take at most [`MAX_VIEWS`] views, evenly spread over the held-out set, and see
//! them at `1/bin` of their size (block means, [`crate::RaySampler::frame_rays_binned`])
//! with `bin` the smallest that keeps their rays within `1/`[`RAY_SHARE`] of the rays the
//! stage trained on.

use crate::losses::SSIM_WINDOW;
use data::Scene;

/// Held-out views the metrics are computed on, at most.
pub const MAX_VIEWS: usize = 12;

/// The metrics' rays are at most this fraction (1/n) of the rays the stage trained on. A
/// forward-only render of a ray takes about half the time of a training ray (the fox's
/// prior: 5,770 rays/s rendered against 2,720 trained), so a fifth of the rays keeps the
/// held-out views near a tenth of the stage's time.
pub const RAY_SHARE: u64 = 5;

#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Frame indices, in the held-out set's order.
    pub frames: Vec<usize>,
    /// Each view is rendered at `1/bin` of its size.
    pub bin: u32,
}

/// The held-out frames the metrics use: all of them up to [`MAX_VIEWS`], else that many
/// evenly spread. The same for every stage, so their renders sit side by side.
pub fn frames(scene: &Scene) -> Vec<usize> {
    let held = &scene.heldout;
    if held.len() > MAX_VIEWS {
        (0..MAX_VIEWS).map(|k| held[k * held.len() / MAX_VIEWS]).collect()
    } else {
        held.clone()
    }
}

/// The plan for `scene`'s held-out set after a stage that trained on `trained_rays` rays.
/// The bin never shrinks a view below SSIM's window.
pub fn plan(scene: &Scene, trained_rays: u64) -> Plan {
    let frames = frames(scene);
    let sizes: Vec<(u64, u64)> = frames
        .iter()
        .filter_map(|&i| scene.frames.get(i))
        .map(|f| (f.intrinsics.width as u64, f.intrinsics.height as u64))
        .collect();
    let budget = (trained_rays / RAY_SHARE).max(1);
    let smallest_side = sizes.iter().map(|&(w, h)| w.min(h)).min().unwrap_or(1);
    let largest_bin = (smallest_side / SSIM_WINDOW as u64).max(1);
    let rays = |b: u64| sizes.iter().map(|&(w, h)| (w / b) * (h / b)).sum::<u64>();
    let bin = (1..=largest_bin).find(|&b| rays(b) <= budget).unwrap_or(largest_bin) as u32;
    Plan { frames, bin }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(frames: usize, heldout: Vec<usize>, w: u32, h: u32) -> Scene {
        let k = geom::Intrinsics::pinhole(100.0, 100.0, w as f64 / 2.0, h as f64 / 2.0, w, h);
        let mut s = Scene::empty(data::Format::TransformsJson, "x".into(), geom::Convention::OpenCv);
        s.frames = (0..frames)
            .map(|i| data::Frame::train(format!("{i}"), "x.png".into(), k, geom::Pose::IDENTITY, None))
            .collect();
        s.heldout = heldout;
        s
    }

    #[test]
    fn views_are_spread_and_binned_to_a_share_of_the_training_rays() {
        // 10 views of 320 × 240 (768,000 pixels): whole after 4 M training rays, at half
        // size after 2 M (192,000 ≤ 409,600), at a third after 400 × 2048.
        let room = scene(80, (0..80).step_by(8).collect(), 320, 240);
        assert_eq!(plan(&room, 4_000_000), Plan { frames: (0..80).step_by(8).collect(), bin: 1 });
        assert_eq!(plan(&room, 2_048_000).bin, 2);
        assert_eq!(plan(&room, 819_200).bin, 3);
        // 32 views of 640 × 480: 12 of them, evenly spread.
        let big = scene(250, (0..250).step_by(8).collect(), 640, 480);
        let p = plan(&big, 819_200);
        assert_eq!(p.frames.len(), MAX_VIEWS);
        assert_eq!(p.frames, frames(&big));
        assert_eq!(p.frames[0], 0);
        assert!(p.frames.windows(2).all(|w| w[0] < w[1]) && *p.frames.last().unwrap() >= 224);
        assert!(12 * (640 / p.bin as u64) * (480 / p.bin as u64) <= 819_200 / RAY_SHARE);
        assert!(12 * (640 / (p.bin as u64 - 1)) * (480 / (p.bin as u64 - 1)) > 819_200 / RAY_SHARE);
        // No view below SSIM's window, however few the training rays.
        assert_eq!(plan(&scene(16, vec![0, 8], 64, 48), 10).bin, 4);
        assert_eq!(plan(&scene(4, vec![], 64, 48), 10).frames, Vec::<usize>::new());
    }
}
