//! The built-in room's ground-truth mesh scored against itself and against a copy shifted
//! by 3 cm, under `neural-rgbd` with the scene's own cameras.

use eval::{evaluate, Protocol, View};

#[test]
fn built_in_room_against_itself_and_shifted() {
    let mut cfg = synth::SynthConfig::room();
    cfg.views = 12;
    cfg.width = 64;
    cfg.height = 48;
    let room = synth::generate(&cfg);
    let views: Vec<View> = room.poses.iter().map(|p| View::new(room.intrinsics, *p)).collect();
    let protocol: Protocol = "neural-rgbd".parse().unwrap();
    let same = evaluate(&room.mesh, &room.mesh, &views, Some(room.bounds), &protocol, 1).unwrap();
    assert!(same.fscore > 0.999, "F against itself = {}", same.fscore);
    assert!(same.objects_fscore.unwrap() > 0.999);
    // A rigid 3 cm shift along x: surfaces facing ±x move 3 cm off themselves (beyond the
    // 2 cm threshold, within the 5 cm one); the others slide within their own plane.
    let mut shifted = room.mesh.clone();
    shifted.vertices.iter_mut().for_each(|v| v[0] += 0.03);
    let moved = evaluate(&shifted, &room.mesh, &views, Some(room.bounds), &protocol, 1).unwrap();
    let (mut facing_x, mut total) = (0.0, 0.0);
    for f in 0..room.mesh.faces.len() {
        let n = room.mesh.face_normal_scaled(f);
        let a = 0.5 * n.length();
        total += a;
        if n.x.abs() > 0.9 * n.length() {
            facing_x += a;
        }
    }
    let expected = 1.0 - facing_x / total;
    // Thin furniture parts (shelf boards, table legs) and wall ends lose some points at 5 cm.
    assert!(moved.fscore > 0.85, "F@5cm after a 3 cm shift = {}", moved.fscore);
    let f2 = moved.fscore_2cm.unwrap();
    assert!(f2 < same.fscore_2cm.unwrap() - 0.1, "F@2cm must drop: {f2}");
    assert!((f2 - expected).abs() < 0.15, "F@2cm {f2} vs the area not facing x {expected}");
}
