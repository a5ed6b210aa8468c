//! Where the plane sweep answers in one training frame, and how well: a picture of the
//! frame with each answered pixel coloured by its error against the scene's metric depth,
//! and the counts. The sweep is the one the indoor prior preset carves with. The free-space term carves up to the sweep's depth, so an answer behind
//! the truth carves through whatever stands in front.
//!
//!   cargo run --release -p nerfprior-prior --example sweep_map -- DATA FRAME OUT.png
//!
//! Colours: green within 0.03 (normalised units) of the truth, red behind it by more,
//! blue in front of it by more; unanswered pixels keep the photograph's grey, darkened.

use prior::stereo::Stereo;
use render::{Aabb32, RaySampler};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, data, frame, out] = &args[..] else {
        return Err("usage: sweep_map DATA FRAME OUT.png".into());
    };
    let scene = data::load(std::path::Path::new(data), &data::LoadOptions::default())?;
    let f: usize = frame.parse()?;
    if !scene.train_indices().contains(&f) {
        return Err(format!("frame {f} is not a training frame of {data}").into());
    }
    let preset = prior::config::PriorConfig::preset(prior::config::Preset::Indoor);
    let st = Stereo::new(&scene, preset.free_space_min_ncc, 2.0 * preset.free_space_margin);
    let sampler = RaySampler::new(&scene)?;
    let rays = sampler.frame_rays(f)?;
    let truth = sampler.metric_depth_targets(&rays, rays.len());
    let bbox = Aabb32::from_aabb(&scene.normalization.box_to_normalized(&scene.bounds));
    let img = &scene.images[f];
    let (w, h) = (img.width as usize, img.height as usize);
    let mut px = vec![0u8; w * h * 3];
    let (mut answered, mut ok, mut behind, mut front) = (0usize, 0usize, 0usize, 0usize);
    // Answers behind the truth by more than the free-space margin carve the surface away.
    let mut carving = 0usize;
    // Signed errors of the answers within 0.03, over the whole frame and its bottom third
    // (in a room, mostly floor): a bias shows as a median away from zero.
    let (mut close, mut close_low) = (Vec::new(), Vec::new());
    for r in 0..rays.len() {
        let [c, row] = rays.pixels[r];
        let i = row as usize * w + c as usize;
        let grey = (img.data[i * 3] as u32 + img.data[i * 3 + 1] as u32 + img.data[i * 3 + 2] as u32) / 6;
        let (o, d) = (rays.origin(r), rays.direction(r));
        let t = render::ray_box(o, d, &bbox).and_then(|(_, t_far)| st.depth(f, [c, row], o, d, t_far));
        let colour = match (t, truth.get(r).copied().flatten()) {
            (Some(t), Some(g)) => {
                answered += 1;
                let e = t - g;
                if e.abs() <= 0.03 {
                    ok += 1;
                    close.push(e);
                    if row as usize >= 2 * h / 3 {
                        close_low.push(e);
                    }
                    [40, 200, 40]
                } else if e > 0.0 {
                    behind += 1;
                    carving += usize::from(e > preset.free_space_margin);
                    [230, 30, 30]
                } else {
                    front += 1;
                    [40, 80, 230]
                }
            }
            _ => [grey as u8; 3],
        };
        px[i * 3..i * 3 + 3].copy_from_slice(&colour);
    }
    let png = data::image::Image8 { width: w as u32, height: h as u32, data: px }.to_png();
    std::fs::write(out, png)?;
    let pct = |n: usize| 100.0 * n as f64 / answered.max(1) as f64;
    println!(
        "frame {f}: {answered} of {} pixels answered; {:.1} % within 0.03, {:.1} % behind the truth, {:.1} % in front",
        rays.len(),
        pct(ok),
        pct(behind),
        pct(front)
    );
    println!(
        "{:.1} % more than the free-space margin ({}) behind: the term carves through the surface along those rays",
        pct(carving),
        preset.free_space_margin
    );
    let median = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
    };
    let (n_all, n_low) = (close.len(), close_low.len());
    println!(
        "median signed error of those within 0.03 (positive: behind the truth): {:+.4} ({n_all}); bottom third {:+.4} ({n_low})",
        median(&mut close),
        median(&mut close_low)
    );
    Ok(())
}
