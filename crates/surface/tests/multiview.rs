//! Root finding on analytic SDFs, source-view selection, projection, patch NCC, and the
//! prior's visibility checks on a prior built by hand with an occluder.

use glam::{DMat3, DVec2, DVec3};
use surface::multiview::{by_opacity, color_difference, first_crossing, patch_ncc, project, Check, SourceViews};

fn samples(f: &dyn Fn(f32) -> f32, t0: f32, t1: f32, n: usize) -> (Vec<f32>, Vec<f32>) {
    let ts: Vec<f32> = (0..n).map(|i| t0 + (t1 - t0) * i as f32 / (n - 1) as f32).collect();
    let v = ts.iter().map(|&t| f(t)).collect();
    (ts, v)
}

#[test]
fn first_crossing_is_exact_on_a_sphere_a_plane_and_a_torus() {
    // A ray from (−2, 0.3, 0.1) along +x into a unit sphere: first hit at x = −sqrt(1 − 0.1).
    let o = [-2.0f32, 0.3, 0.1];
    let sphere = |t: f32| ((o[0] + t).powi(2) + o[1] * o[1] + o[2] * o[2]).sqrt() - 1.0;
    let (ts, v) = samples(&sphere, 0.0, 4.0, 33);
    let t = first_crossing(&ts, &v, sphere, 30, 1e-7).unwrap();
    let exact = 2.0 - (1.0f32 - 0.1).sqrt();
    assert!((t - exact).abs() < 1e-4, "sphere: {t} vs {exact}");
    // The second crossing (leaving the sphere) is not the first.
    assert!(t < 2.0);
    // A tilted plane seen from inside a room (free space positive).
    let plane = |t: f32| 3.0 - 0.6 * t;
    let (ts, v) = samples(&plane, 0.0, 10.0, 16);
    assert!((first_crossing(&ts, &v, plane, 30, 1e-7).unwrap() - 5.0).abs() < 1e-4);
    // A torus grazed by the ray: two crossings, the first returned.
    let torus = |t: f32| {
        let p = [-1.5 + t, 0.0f32, 0.05];
        let ring = (p[0] * p[0] + p[1] * p[1]).sqrt() - 0.6;
        (ring * ring + p[2] * p[2]).sqrt() - 0.25
    };
    let (ts, v) = samples(&torus, 0.0, 3.0, 64);
    let t = first_crossing(&ts, &v, torus, 40, 1e-7).unwrap();
    let exact = 1.5 - 0.6 - (0.25f32 * 0.25 - 0.05 * 0.05).sqrt();
    assert!((t - exact).abs() < 1e-4, "torus: {t} vs {exact}");
    // No sign change: none.
    let far = |t: f32| 1.0 + t;
    let (ts, v) = samples(&far, 0.0, 1.0, 8);
    assert!(first_crossing(&ts, &v, far, 10, 1e-6).is_none());
}

fn look(eye: DVec3, target: DVec3) -> geom::Pose {
    geom::Pose::look_at(eye, target, DVec3::Z).unwrap()
}

#[test]
fn source_views_are_near_and_look_the_same_way() {
    // Cameras on a line looking +y, and one looking the opposite way right next to frame 0.
    let mut poses: Vec<geom::Pose> =
        (0..6).map(|i| look(DVec3::new(i as f64 * 0.2, 0.0, 1.0), DVec3::new(i as f64 * 0.2, 5.0, 1.0))).collect();
    poses.push(look(DVec3::new(0.05, 0.0, 1.0), DVec3::new(0.05, -5.0, 1.0)));
    let train: Vec<usize> = (0..7).collect();
    let sv = SourceViews::new(&poses, &train, 2, 60.0);
    assert_eq!(sv.of_frame[0], vec![1, 2]);
    assert_eq!(sv.of_frame[3].len(), 2);
    assert!(sv.of_frame[3].contains(&2) && sv.of_frame[3].contains(&4));
    assert!(!sv.of_frame[0].contains(&6), "the backwards camera is not a source");
    assert!(sv.of_frame[6].is_empty());
    let _ = DMat3::IDENTITY;
}

#[test]
fn projection_and_ncc() {
    let k = geom::Intrinsics::pinhole(100.0, 100.0, 32.0, 24.0, 64, 48);
    let pose = look(DVec3::ZERO, DVec3::new(0.0, 1.0, 0.0));
    let (px, z) = project(&k, &pose, DVec3::new(0.0, 2.0, 0.0)).unwrap();
    assert!((px - DVec2::new(32.0, 24.0)).length() < 1e-9 && (z - 2.0).abs() < 1e-9);
    assert!(project(&k, &pose, DVec3::new(0.0, -2.0, 0.0)).is_none(), "behind the camera");
    assert!(project(&k, &pose, DVec3::new(5.0, 1.0, 0.0)).is_none(), "outside the image");
    let mut a = data::image::Image8::new(64, 48);
    for r in 0..48 {
        for c in 0..64 {
            let v = ((c * 37 + r * 91) % 255) as u8;
            a.set(c, r, [v, v, v]);
        }
    }
    // The same texture shifted by (3, 2) pixels: perfect correlation at the shifted spot.
    let mut b = data::image::Image8::new(64, 48);
    for r in 0..46 {
        for c in 0..61 {
            let p = a.get(c, r);
            b.set(c + 3, r + 2, p.map(|x| (x * 255.0).round() as u8));
        }
    }
    let n = patch_ncc(&a, DVec2::new(20.5, 20.5), &b, DVec2::new(23.5, 22.5), 7).unwrap();
    assert!(n > 0.999, "{n}");
    let m = patch_ncc(&a, DVec2::new(20.5, 20.5), &b, DVec2::new(30.5, 12.5), 7).unwrap();
    assert!(m < 0.9, "{m}");
    assert!(patch_ncc(&a, DVec2::new(1.5, 1.5), &b, DVec2::new(23.5, 22.5), 7).is_none(), "patch leaves the image");
    let flat = data::image::Image8::new(64, 48);
    assert!(patch_ncc(&flat, DVec2::new(20.5, 20.5), &b, DVec2::new(23.5, 22.5), 7).is_none(), "flat patch");
}

/// A prior built by hand in the box [−1, 1]³ (vertices every 0.05): a wall, the slab
/// z ∈ [0.5, 0.7] across the whole box, and an occluder, the bar x ∈ [−0.5, −0.2],
/// z ∈ [−0.3, 0] along all of y, which alone has appearance features (so its colour
/// differs from the wall's).
fn wall_and_occluder_prior() -> prior::Prior {
    let cfg = prior::FieldConfig {
        resolution: [41, 41, 41],
        density_components: 1,
        appearance_components: 1,
        mlp_hidden: 16,
        ..prior::FieldConfig::default()
    };
    let mut f = prior::RadianceField::new(cfg, geom::Aabb::new(DVec3::splat(-1.0), DVec3::splat(1.0)), 7);
    let at = |i: usize| -1.0 + i as f32 * 0.05;
    let inside = |v: f32, lo: f32, hi: f32| v >= lo - 1e-4 && v <= hi + 1e-4;
    for t in [&mut f.density, &mut f.appearance] {
        t.params.iter_mut().for_each(|p| *p = 0.0);
    }
    let n = 41;
    // Mode 0: plane XY (constant) × line Z (the wall's slab); density only.
    let (p0, l0) = (f.density.plane_offset(0), f.density.line_offset(0));
    f.density.params[p0..p0 + n * n].iter_mut().for_each(|p| *p = 4.0);
    for k in 0..n {
        f.density.params[l0 + k] = if inside(at(k), 0.5, 0.7) { 4.0 } else { 0.0 };
    }
    // Mode 1: plane XZ (the bar's cross-section, stored [z][x]) × line Y (constant).
    for t in [&mut f.density, &mut f.appearance] {
        let (p1, l1) = (t.plane_offset(1), t.line_offset(1));
        for z in 0..n {
            for x in 0..n {
                t.params[p1 + z * n + x] =
                    if inside(at(x), -0.5, -0.2) && inside(at(z), -0.3, 0.0) { 4.0 } else { 0.0 };
            }
        }
        t.params[l1..l1 + n].iter_mut().for_each(|p| *p = 4.0);
    }
    // A stronger basis so the bar's features move the (randomly initialised) colour MLP.
    f.basis.iter_mut().for_each(|b| *b *= 10.0);
    prior::Prior::new(f, 0.01, geom::Normalization::IDENTITY)
}

#[test]
fn a_source_ray_into_an_occluded_point_is_invisible() {
    let prior = wall_and_occluder_prior();
    let p = [0.0f32, 0.0, 0.5]; // on the wall's face, seen from the reference view below it
    let clear = [0.6f32, 0.0, -0.8]; // source view whose ray to p passes right of the bar
    let blocked = [-0.6f32, 0.0, -0.8]; // source view whose ray to p crosses the bar
                                        // What each source camera photographs along its ray through p: the first opaque thing
                                        // (the prior rendered from the camera to well past p).
    let photo = |o: [f32; 3]| {
        let d = glam::Vec3::from_array(p) - glam::Vec3::from_array(o);
        let seg = prior::Segment { origin: o, direction: d.normalize().to_array(), t0: 0.0, t1: d.length() + 0.3 };
        let (c, a) = prior.render_segments(&[seg], 512)[0];
        assert!(a > 0.99, "the ray ends on something opaque ({a})");
        c
    };
    let (seen_clear, seen_blocked) = (photo(clear), photo(blocked));
    assert!(
        color_difference(seen_clear, seen_blocked) > 0.05,
        "the bar and the wall differ in colour (the set-up): {seen_clear:?} {seen_blocked:?}"
    );

    let check = Check::default();
    let pairs = [(clear, p), (blocked, p)];
    let local = check.prior_colors(&prior, &pairs);
    for (i, (&(c, acc), photo)) in local.iter().zip([seen_clear, seen_blocked]).enumerate() {
        assert!(acc > 0.95, "pair {i}: the wall fills the local interval ({acc})");
        let visible = color_difference(c, photo) < check.t0;
        let visible_normalized = color_difference(by_opacity(c, acc), photo) < check.t0;
        assert_eq!((visible, visible_normalized), (i == 0, i == 0), "pair {i}: Eq. 6 on the local rendering");
    }
    let t = check.prior_transmittance(&prior, &pairs);
    assert!(t[0] > 0.95 && t[1] < 0.05, "transmittance to just before p: clear {}, blocked {}", t[0], t[1]);
}
