//! The protocols on a box room with a table labelled OBJECT, seen by 20 cameras inside.

mod common;

use common::*;
use eval::protocols::neural_rgbd;
use eval::{evaluate, evaluate_files, EvalError, Metrics, NeuralRgbdParams, Protocol};
use geom::{Aabb, TriMesh};
use glam::DVec3;

fn bounds() -> Aabb {
    Aabb::new(DVec3::ZERO, DVec3::from_array(ROOM))
}

fn nrgbd() -> Protocol {
    "neural-rgbd".parse().unwrap()
}

#[test]
fn ground_truth_against_itself_scores_perfectly() {
    let gt = room(0.0, DVec3::ZERO, true);
    let views = room_views();
    // The two sample sets differ (the ground truth gets its own seed), so distances are
    // those between independent samples of one surface: about 0.5 cm at 1 per cm².
    let m = evaluate(&gt, &gt, &views, Some(bounds()), &nrgbd(), 11).unwrap();
    assert_eq!(m.fscore, 1.0, "{m}");
    assert!(m.fscore_2cm.unwrap() > 0.995, "{m}");
    assert!(m.accuracy < 0.006 && m.completeness < 0.006, "{m}");
    assert!(m.normal_consistency > 0.995, "{m}");
    assert_eq!(m.objects_fscore, Some(1.0), "{m}");
    assert!(m.points_objects_gt.unwrap() > 10_000);
    assert!(m.gt_culled);

    for name in ["replica", "scannet", "dtu-like"] {
        let m = evaluate(&gt, &gt, &views, Some(bounds()), &name.parse().unwrap(), 11).unwrap();
        assert_eq!(m.fscore, 1.0, "{m}");
        assert_eq!(m.objects_fscore, Some(1.0), "{m}");
        assert_eq!(m.gt_culled, name == "replica");
    }
}

#[test]
fn copy_moved_3cm_along_its_normals() {
    // Every side of the room 3 cm further in, the table 3 cm larger: every point is 3 cm
    // from the other surface (√(3² + r²) from its nearest sample), except a band at the
    // foot of the table, where the raised floor cuts the ground truth's sides.
    let gt = room(0.0, DVec3::ZERO, true);
    let pred = room(0.03, DVec3::ZERO, true);
    let views = room_views();
    let m = evaluate(&pred, &gt, &views, Some(bounds()), &nrgbd(), 12).unwrap();
    assert!(m.fscore_2cm.unwrap() < 0.01, "{m}");
    assert!(m.fscore > 0.98, "{m}");
    assert!((m.accuracy - 0.03).abs() < 0.0015 && (m.completeness - 0.03).abs() < 0.0015, "{m}");
    assert!(m.objects_fscore_2cm.unwrap() < 0.05 && m.objects_fscore.unwrap() > 0.97, "{m}");

    let s = evaluate(&pred, &gt, &views, None, &"scannet".parse().unwrap(), 12).unwrap();
    assert_eq!(s.fscore_2cm, Some(0.0), "{s}");
    assert!(s.fscore > 0.98, "{s}");
    let r = evaluate(&pred, &gt, &views, None, &"replica".parse().unwrap(), 12).unwrap();
    assert!(r.fscore_2cm.unwrap() < 0.01 && r.fscore > 0.97, "{r}");
    assert!((r.accuracy - 3.0).abs() < 0.4, "replica reports cm: {r}");
}

#[test]
fn copy_shifted_3cm_along_x() {
    // A rigid shift moves the sides facing ±x by 3 cm and slides the others within their
    // own planes, so at 2 cm only the area not facing ±x is matched: P ≈ R ≈ F ≈ that
    // fraction of the (culled) surface. At 5 cm everything is.
    let gt = room(0.0, DVec3::ZERO, true);
    let pred = room(0.0, DVec3::new(0.03, 0.0, 0.0), true);
    let views = room_views();
    // Bounds wide enough for the shifted walls (GO-Surf's culling boxes have a margin too).
    let b = bounds().padded(0.1);
    let m = evaluate(&pred, &gt, &views, Some(b), &nrgbd(), 13).unwrap();
    let (culled, _) = neural_rgbd::cull(&gt, &views, Some(b), &NeuralRgbdParams::default()).unwrap();
    let (along_x, total) = area_facing(&culled, DVec3::X);
    let expected = 1.0 - along_x / total;
    assert!((0.6..0.8).contains(&expected), "{expected}");
    assert!((m.fscore_2cm.unwrap() - expected).abs() < 0.03, "{} vs {expected}\n{m}", m.fscore_2cm.unwrap());
    assert!(m.fscore > 0.98, "{m}");
}

#[test]
fn a_bare_room_is_good_overall_and_poor_on_objects() {
    let gt = room(0.0, DVec3::ZERO, true);
    let bare = room(0.0, DVec3::ZERO, false);
    let m = evaluate(&bare, &gt, &room_views(), Some(bounds()), &nrgbd(), 14).unwrap();
    assert!(m.fscore > 0.9, "{m}");
    assert!(m.objects_fscore.unwrap() < 0.4, "{m}");
    assert!(m.objects_recall.unwrap() < 0.3, "{m}");
}

#[test]
fn bad_inputs_give_clear_errors() {
    let gt = room(0.0, DVec3::ZERO, true);
    let views = room_views();
    let empty = TriMesh::default();
    let e = evaluate(&empty, &gt, &views, None, &nrgbd(), 0).unwrap_err();
    assert!(matches!(e, EvalError::EmptyPrediction { .. }), "{e}");
    assert!(e.to_string().contains("predicted mesh"), "{e}");

    // A prediction 100 m away is outside every camera: culling leaves nothing. Without a
    // far plane (replica), only the cameras looking away from it rule it out.
    let far = room(0.0, DVec3::new(100.0, 0.0, 0.0), false);
    let e = evaluate(&far, &gt, &views, None, &nrgbd(), 0).unwrap_err();
    assert!(matches!(e, EvalError::EmptyPrediction { .. }) && e.to_string().contains("culled every face"), "{e}");
    let behind = room(0.0, DVec3::new(-100.0, 0.0, 0.0), false);
    let e = evaluate(&behind, &gt, &views[..1], None, &"replica".parse().unwrap(), 0).unwrap_err();
    assert!(matches!(e, EvalError::EmptyPrediction { .. }), "{e}");

    let e = evaluate(&gt, &gt, &[], None, &nrgbd(), 0).unwrap_err();
    assert!(matches!(e, EvalError::NoViews { .. }), "{e}");

    let mut broken = gt.clone();
    broken.faces.push([0, 1, u32::MAX]);
    let e = evaluate(&gt, &broken, &views, None, &nrgbd(), 0).unwrap_err();
    assert!(matches!(e, EvalError::InvalidMesh { .. }) && e.to_string().contains("ground-truth mesh"), "{e}");

    assert!(matches!("chamfer".parse::<Protocol>(), Err(EvalError::UnknownProtocol(_))));
    let mut bad_view = views.clone();
    bad_view[3].intrinsics.fx = 0.0;
    let e = evaluate(&gt, &gt, &bad_view, None, &nrgbd(), 0).unwrap_err();
    assert!(matches!(e, EvalError::InvalidView { index: 3, .. }), "{e}");
}

#[test]
fn files_json_and_table() {
    let dir = tempfile::tempdir().unwrap();
    let gt_path = dir.path().join("gt.ply");
    let pred_path = dir.path().join("pred.ply");
    let gt = room(0.0, DVec3::ZERO, true);
    geom::ply::write(&gt_path, &gt).unwrap();
    geom::ply::write(&pred_path, &room(0.01, DVec3::ZERO, true)).unwrap();
    let views = room_views();
    let protocol: Protocol = "scannet".parse().unwrap();
    let m = evaluate_files(&pred_path, &gt_path, &views, None, &protocol, 0).unwrap();
    assert!(m.objects_fscore.is_some(), "labels survive the PLY round trip");

    let missing = dir.path().join("missing.ply");
    let e = evaluate_files(&missing, &gt_path, &views, None, &protocol, 0).unwrap_err();
    assert!(e.to_string().contains("missing.ply"), "{e}");

    let json = serde_json::to_value(&m).unwrap();
    for key in eval::metrics::REQUIRED_KEYS.iter().chain(&["culling"]) {
        assert!(json.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(json["protocol"], "scannet");
    assert_eq!(json["unit"], "m");
    let back: Metrics = serde_json::from_value(json).unwrap();
    assert_eq!(back, m);
    let table = m.to_string();
    assert!(table.contains("F-score @ 0.05 m") && table.contains("objects F-score"), "{table}");
}
