//! Every stage's result checked before the next one starts: a stage whose result is useless
//! (a prior that stops too few rays for the kind of scene, a surface that did not learn,
//! an empty mesh, figures that are not numbers) stops the run with the likely cause and
//! what to try, instead of handing its result on as if it had succeeded.

use serde::Serialize;

/// Least share of the training rays a room's prior stops inside its box: seen from inside,
/// nearly every ray meets a wall, while a prior whose box misses the scene stops only a
/// small share.
pub const ROOM_MIN_COVERAGE: f64 = 0.5;
/// The surface's held-out PSNR may lie this far below the prior's before it counts as not
/// having learned (a surface that learned the images renders them about as well as its
/// prior).
pub const SURFACE_MAX_PSNR_GAP: f64 = 10.0;
/// A prior whose held-out PSNR stays below this has not learned the images (an empty field,
/// which renders only its background, scores well below it).
pub const PRIOR_MIN_PSNR: f64 = 10.0;
/// Fewer faces than this is no reconstruction of a scene.
pub const MIN_MESH_FACES: u64 = 100;

/// Each stage's verdict in `metrics.json`: "ok", "failed: why and what to try", or
/// "not run".
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Status {
    pub prior: String,
    pub surface: String,
    pub evaluation: String,
}

impl Default for Status {
    fn default() -> Self {
        let not_run = || "not run".to_string();
        Status { prior: not_run(), surface: not_run(), evaluation: not_run() }
    }
}

impl Status {
    /// "ok" or "failed: …" of a check.
    pub fn verdict(check: &Result<(), String>) -> String {
        match check {
            Ok(()) => "ok".into(),
            Err(why) => format!("failed: {why}"),
        }
    }
}

fn number(v: &serde_json::Value, key: &str) -> Option<f64> {
    v.get(key).and_then(|x| x.as_f64())
}

/// The prior's figures (`prior/metrics.json`) and, for a room, the share of the training
/// rays it stops inside its box.
pub fn check_prior(kind: data::SceneKind, metrics: &serde_json::Value, coverage: Option<f64>) -> Result<(), String> {
    let psnr = match number(metrics, "heldout_psnr") {
        Some(p) if p.is_finite() => p,
        _ => {
            return Err("the prior's held-out PSNR is not a number: its training diverged or no held-out view \
                        rendered (try a lower learning rate in a --prior-config file, or check the images with \
                        `nerfprior inspect`)"
                .into())
        }
    };
    if psnr < PRIOR_MIN_PSNR {
        let iterations = number(metrics, "iterations").unwrap_or(f64::NAN);
        return Err(format!(
            "the prior's held-out PSNR is {psnr:.1} dB after {iterations} iterations (at least {PRIOR_MIN_PSNR} dB \
             expected): it has not learned the images. Train it longer (--prior-iters), or check the images and \
             their poses with `nerfprior inspect`"
        ));
    }
    if kind == data::SceneKind::Indoor {
        let c = coverage.unwrap_or(0.0);
        if c < ROOM_MIN_COVERAGE {
            return Err(format!(
                "the prior stops only {:.1} % of the training rays inside its box, where a room seen from inside \
                 stops nearly all (at least {:.0} % expected): the box most likely misses the scene. Check the \
                 bounds `nerfprior inspect` prints; give the dataset a box (aabb_scale, a scale_mat, sparse \
                 points or depth) or --preset object if the cameras look at an object from outside. If the box \
                 does hold the room, leave the prior's `background` at \"auto\" or \"random\": against a fixed \
                 colour, plain walls of that colour are left open",
                100.0 * c,
                100.0 * ROOM_MIN_COVERAGE
            ));
        }
    }
    Ok(())
}

/// The surface's figures (`surface/metrics.json`) against the prior's.
pub fn check_surface(prior: &serde_json::Value, surface: &serde_json::Value) -> Result<(), String> {
    let psnr = number(surface, "heldout_psnr").filter(|p| p.is_finite()).ok_or_else(|| {
        "the surface's held-out PSNR is not a number: its training diverged (try fewer --surface-iters \
         or --keep-preset)"
            .to_string()
    })?;
    if let Some(p) = number(prior, "heldout_psnr").filter(|p| p.is_finite()) {
        if psnr < p - SURFACE_MAX_PSNR_GAP {
            return Err(format!(
                "the surface's held-out PSNR is {psnr:.1} dB, {:.1} dB below the prior's {p:.1} dB: the surface did \
                 not learn the scene (its start may not fit it: try --preset indoor or object, or --keep-preset to \
                 see whether the prior's survey changed it for the worse)",
                p - psnr
            ));
        }
    }
    let faces = surface.get("mesh_faces").and_then(|x| x.as_u64()).unwrap_or(0);
    if faces < MIN_MESH_FACES {
        return Err(format!(
            "the mesh has {faces} faces (at least {MIN_MESH_FACES} expected): the SDF has next to no zero level inside \
             its box (try more --surface-iters, a higher --mesh-res, or check the box with `nerfprior inspect`)"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_prior_that_misses_the_room_fails_and_an_object_is_not_held_to_it() {
        let good = json!({ "heldout_psnr": 28.0, "iterations": 400 });
        assert!(check_prior(data::SceneKind::Indoor, &good, Some(0.99)).is_ok());
        let e = check_prior(data::SceneKind::Indoor, &good, Some(0.188)).unwrap_err();
        assert!(e.contains("18.8 %") && e.contains("misses the scene"), "{e}");
        assert!(check_prior(data::SceneKind::Indoor, &good, None).is_err(), "no survey: nothing stopped");
        // An object before a background stops few rays (here 30 %).
        assert!(check_prior(data::SceneKind::Object, &good, Some(0.3)).is_ok());
        let nan = json!({ "heldout_psnr": null });
        assert!(check_prior(data::SceneKind::Object, &nan, Some(0.3)).unwrap_err().contains("not a number"));
        let empty = json!({ "heldout_psnr": 4.8, "iterations": 20 });
        let e = check_prior(data::SceneKind::Indoor, &empty, Some(0.0)).unwrap_err();
        assert!(e.contains("4.8 dB after 20 iterations") && e.contains("--prior-iters"), "{e}");
    }

    #[test]
    fn a_surface_that_did_not_learn_or_left_no_mesh_fails() {
        let prior = json!({ "heldout_psnr": 28.0 });
        assert!(check_surface(&prior, &json!({ "heldout_psnr": 27.0, "mesh_faces": 50000 })).is_ok());
        let e = check_surface(&prior, &json!({ "heldout_psnr": 4.0, "mesh_faces": 50000 })).unwrap_err();
        assert!(e.contains("24.0 dB below") && e.contains("did not learn"), "{e}");
        let e = check_surface(&prior, &json!({ "heldout_psnr": 27.0, "mesh_faces": 0 })).unwrap_err();
        assert!(e.contains("0 faces"), "{e}");
        let e = check_surface(&prior, &json!({ "heldout_psnr": "NaN", "mesh_faces": 50000 })).unwrap_err();
        assert!(e.contains("not a number"), "{e}");
        assert_eq!(Status::verdict(&Ok(())), "ok");
        assert!(Status::verdict(&Err("x".into())).starts_with("failed: "));
    }
}
