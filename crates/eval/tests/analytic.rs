//! Metrics on shapes whose answers are known in closed form.

mod common;

use common::*;
use eval::protocols::neural_rgbd;
use eval::{evaluate, NeuralRgbdParams, Protocol, ReplicaParams, View};
use geom::{label, Intrinsics, Pose, TriMesh};
use glam::DVec3;

/// `neural-rgbd` with denser sampling. Between two concentric spheres δ apart, the
/// distance from a sample to the nearest sample of the other surface is √(δ² + r²), r the
/// in-plane distance to the nearest sample; for uniform samples of density ρ,
/// E[r²] = 1/(πρ). At GO-Surf's 1 per cm² that is √(1 + 0.32) ≈ 1.15·δ for δ = 1 cm;
/// at 10 per cm² it is √(1 + 0.032) ≈ 1.016·δ, inside the 5 % the test allows.
fn dense() -> Protocol {
    Protocol::NeuralRgbd(NeuralRgbdParams { samples_per_area: 1e5, ..Default::default() })
}

#[test]
fn concentric_spheres() {
    // Level 6: edges of about 1.6 cm; the flat faces sag below the sphere by at most
    // e²/8 ≈ 0.03 mm, negligible against δ.
    let gt = icosphere(6, 1.0);
    let views = sphere_views(3.0);
    let near = evaluate(&icosphere(6, 1.01), &gt, &views, None, &dense(), 1).unwrap();
    assert!((near.accuracy - 0.01).abs() < 0.0005, "accuracy {}", near.accuracy);
    assert!((near.completeness - 0.01).abs() < 0.0005, "completeness {}", near.completeness);
    assert!((near.chamfer - 0.01).abs() < 0.0005);
    assert_eq!(near.fscore, 1.0);
    assert!(near.normal_consistency > 0.999);
    // Nothing is hidden from ten cameras around a sphere: culling keeps every face.
    assert!(near.culling.contains("in ≥ 1 of 10 views"));

    let far = evaluate(&icosphere(6, 1.06), &gt, &views, None, &dense(), 1).unwrap();
    assert!((far.accuracy - 0.06).abs() < 0.003, "accuracy {}", far.accuracy);
    assert_eq!(far.fscore, 0.0);
    assert_eq!(far.precision, 0.0);
    assert_eq!(far.recall, 0.0);
}

/// A flat square of side 1 centred at the origin in the plane z = 0, rotated by `tilt`
/// radians about the x axis.
fn plane(tilt: f64) -> TriMesh {
    let mut m = TriMesh::default();
    add_quad(&mut m, DVec3::new(-0.5, -0.5, 0.0), DVec3::X, DVec3::Y, 0.05, label::WALL);
    let r = glam::DMat3::from_rotation_x(tilt);
    for p in &mut m.vertices {
        *p = (r * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).as_vec3().to_array();
    }
    m
}

#[test]
fn normal_consistency_of_a_tilted_plane_is_the_cosine() {
    // Every nearest-neighbour pair pairs a normal with the other plane's normal, so
    // NC = |cos tilt| exactly, whatever the pairs are.
    let views = [View::new(
        Intrinsics::pinhole(100.0, 100.0, 80.0, 60.0, 160, 120),
        Pose::look_at(DVec3::new(0.0, 0.0, 2.0), DVec3::ZERO, DVec3::Y).unwrap(),
    )];
    let protocol: Protocol = "neural-rgbd".parse().unwrap();
    for deg in [10.0f64, 30.0] {
        let t = deg.to_radians();
        let m = evaluate(&plane(t), &plane(0.0), &views, None, &protocol, 3).unwrap();
        assert!((m.normal_consistency - t.cos()).abs() < 1e-3, "{deg}°: {} vs {}", m.normal_consistency, t.cos());
    }
}

/// A 4 m × 4 m wall in the plane x = 0 facing −x, and a 0.5 m box behind it.
fn wall_and_box(with_box: bool) -> TriMesh {
    let mut m = TriMesh::default();
    add_quad(&mut m, DVec3::new(0.0, -2.0, -2.0), DVec3::Z * 4.0, DVec3::Y * 4.0, 0.1, label::WALL);
    if with_box {
        add_box(&mut m, DVec3::new(1.0, -0.25, -0.25), DVec3::new(1.5, 0.25, 0.25), false, 0.05, |_| {
            Some(label::OBJECT)
        });
    }
    m
}

/// Three cameras 2 m before the wall, looking at it. Their round positions aim some rays
/// at the box's round-numbered vertices exactly through the wall's shared triangle edges,
/// where an unguarded ray–triangle test lets them through: culling must still hide the box.
fn cameras_before_the_wall() -> Vec<View> {
    [-0.5, 0.0, 0.5]
        .iter()
        .map(|&y| {
            let eye = DVec3::new(-2.0, y, 0.0);
            View::new(
                Intrinsics::pinhole(80.0, 80.0, 80.0, 60.0, 160, 120),
                Pose::look_at(eye, DVec3::new(1.0, y, 0.0), DVec3::Z).unwrap(),
            )
        })
        .collect()
}

#[test]
fn hidden_box_is_culled_by_neural_rgbd_and_kept_by_replica() {
    let views = cameras_before_the_wall();
    let gt = wall_and_box(true);

    // The box is in every frustum but behind the wall from every camera.
    let (culled, _) = neural_rgbd::cull(&gt, &views, None, &NeuralRgbdParams::default()).unwrap();
    let labels = culled.face_labels.as_ref().unwrap();
    assert!(!labels.contains(&label::OBJECT), "a box face survived occlusion culling");
    assert!(labels.contains(&label::WALL));
    let (kept, _) = eval::protocols::replica::cull(&gt, &views);
    assert!(kept.face_labels.as_ref().unwrap().contains(&label::OBJECT));

    // So a prediction without the box is complete under neural-rgbd, not under replica,
    // where the box's 1.5 m² are missing from the seen part of the wall.
    let pred = wall_and_box(false);
    let n = evaluate(&pred, &gt, &views, None, &"neural-rgbd".parse().unwrap(), 5).unwrap();
    assert!(n.recall > 0.999 && n.fscore > 0.999, "{n}");
    assert_eq!(n.objects_fscore, None, "no object is left in the culled ground truth");
    let r = evaluate(&pred, &gt, &views, None, &Protocol::Replica(ReplicaParams::default()), 5).unwrap();
    assert!(r.recall < 0.97, "{r}");
    assert_eq!(r.objects_recall, Some(0.0));
    assert!(r.gt_culled && n.gt_culled);
}
