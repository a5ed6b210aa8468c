//! Camera-to-world poses and the conventions they arrive in.
//!
//! Inside the project every pose is a camera-to-world rigid transform in the **OpenCV**
//! camera convention (+x right, +y down, +z forward). Formats that store OpenGL/Blender
//! poses (+x right, +y up, the camera looking along −z: NeRF-synthetic, instant-ngp,
//! Neural RGB-D) are converted exactly once, when they are loaded, by flipping the
//! camera's y and z axes; writers convert back.

use glam::{DMat3, DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

/// How a camera's local axes are laid out in a stored pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    /// +x right, +y down, +z forward (OpenCV, COLMAP, IDR/NeuS/MonoSDF, 7-Scenes).
    OpenCv,
    /// +x right, +y up, −z forward (OpenGL, Blender, NeRF, instant-ngp, Neural RGB-D).
    OpenGl,
}

impl std::fmt::Display for Convention {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Convention::OpenCv => "OpenCV (x right, y down, z forward)",
            Convention::OpenGl => "OpenGL/Blender (x right, y up, -z forward)",
        })
    }
}

/// What is wrong with a stored pose matrix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("the pose contains a non-finite number (NaN or infinity)")]
    NotFinite,
    #[error("the pose's rotation is singular (determinant {0:.3e})")]
    Singular(f64),
    #[error("the pose's rotation is not orthonormal (max |RᵀR − I| = {0:.3e})")]
    NotOrthonormal(f64),
    #[error("the pose's rotation is a reflection (determinant {0:.3})")]
    Reflection(f64),
    #[error("the pose's last row is {0:?}, expected [0, 0, 0, 1]")]
    BadLastRow([f64; 4]),
    #[error("the camera centre is {0:e} units from the origin, beyond any capture (at most {MAX_CENTRE_DISTANCE:e})")]
    FarAway(f64),
}

/// The farthest a camera centre may be from the world origin: well beyond an Earth-centred
/// frame (about 6.4e6 metres), far below where a float loses the millimetres.
pub const MAX_CENTRE_DISTANCE: f64 = 1e9;

/// A rigid camera-to-world transform, OpenCV camera convention.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Columns are the camera's x, y, z axes expressed in world coordinates.
    pub rotation: DMat3,
    /// The camera centre in world coordinates.
    pub translation: DVec3,
}

/// Flip of the camera's y and z axes: OpenGL ↔ OpenCV (its own inverse).
const FLIP_YZ: DMat3 = DMat3::from_cols(DVec3::X, DVec3::NEG_Y, DVec3::NEG_Z);

/// Tolerance on |RᵀR − I| accepted from files (poses are often stored with 6–8 digits).
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-3;

impl Pose {
    pub const IDENTITY: Pose = Pose { rotation: DMat3::IDENTITY, translation: DVec3::ZERO };

    /// A pose from a rotation (camera-to-world, OpenCV) and the camera centre.
    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Pose { rotation, translation }
    }

    /// Reads a 4×4 camera-to-world matrix stored in `convention`, checks it and converts it
    /// to the internal OpenCV convention. Rotations within [`ORTHONORMAL_TOLERANCE`] of
    /// orthonormal are re-orthonormalised; anything else is rejected.
    pub fn from_c2w(m: DMat4, convention: Convention) -> Result<Self, PoseError> {
        let cols = m.to_cols_array();
        if cols.iter().any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        let last = m.row(3);
        if (last - DVec4::new(0.0, 0.0, 0.0, 1.0)).abs().max_element() > 1e-6 {
            return Err(PoseError::BadLastRow(last.to_array()));
        }
        let r = DMat3::from_mat4(m);
        let det = r.determinant();
        if det.abs() < 1e-9 {
            return Err(PoseError::Singular(det));
        }
        if det < 0.0 {
            return Err(PoseError::Reflection(det));
        }
        let err = orthonormality_error(r);
        if err > ORTHONORMAL_TOLERANCE {
            return Err(PoseError::NotOrthonormal(err));
        }
        let centre = m.w_axis.truncate();
        if centre.length() > MAX_CENTRE_DISTANCE {
            return Err(PoseError::FarAway(centre.length()));
        }
        let r = orthonormalize(r);
        let rotation = match convention {
            Convention::OpenCv => r,
            Convention::OpenGl => r * FLIP_YZ,
        };
        Ok(Pose { rotation, translation: m.w_axis.truncate() })
    }

    /// Reads a world-to-camera rotation and translation (x_cam = R x_world + t), as COLMAP
    /// and OpenCV store extrinsics.
    pub fn from_w2c(r_w2c: DMat3, t_w2c: DVec3) -> Result<Self, PoseError> {
        let mut m = DMat4::from_mat3(r_w2c);
        m.w_axis = t_w2c.extend(1.0);
        if m.to_cols_array().iter().any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        let c2w = m.inverse();
        Pose::from_c2w(c2w, Convention::OpenCv)
    }

    /// The 4×4 camera-to-world matrix in `convention`.
    pub fn to_c2w(&self, convention: Convention) -> DMat4 {
        let r = match convention {
            Convention::OpenCv => self.rotation,
            Convention::OpenGl => self.rotation * FLIP_YZ,
        };
        let mut m = DMat4::from_mat3(r);
        m.w_axis = self.translation.extend(1.0);
        m
    }

    /// World-to-camera rotation and translation (x_cam = R x_world + t), OpenCV.
    pub fn to_w2c(&self) -> (DMat3, DVec3) {
        let rt = self.rotation.transpose();
        (rt, -(rt * self.translation))
    }

    /// The camera centre in world coordinates.
    pub fn center(&self) -> DVec3 {
        self.translation
    }

    /// The viewing direction (camera +z) in world coordinates.
    pub fn forward(&self) -> DVec3 {
        self.rotation.z_axis
    }

    /// Maps a point from camera to world coordinates.
    pub fn camera_to_world(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// Maps a point from world to camera coordinates.
    pub fn world_to_camera(&self, p: DVec3) -> DVec3 {
        self.rotation.transpose() * (p - self.translation)
    }

    /// A camera at `eye` looking at `target`, with `up` roughly the world's up direction.
    /// Returns `None` when the viewing direction is parallel to `up` or zero.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> Option<Self> {
        let z = (target - eye).try_normalize()?;
        // Right-handed with y down: right = forward × up, down = forward × right.
        let x = z.cross(up).try_normalize()?;
        let y = z.cross(x);
        Some(Pose { rotation: DMat3::from_cols(x, y, z), translation: eye })
    }
}

/// The frames of `candidates` other than `i` that look the same way as frame `i` (forward
/// axes within `max_angle` radians) from another place, as `(frame, centre distance,
/// angle)`: what source views for frame `i` are chosen from (the plane sweep's, the
/// multi-view constraint's), each ranking them its own way.
pub fn views_facing_alike(poses: &[Pose], candidates: &[usize], i: usize, max_angle: f64) -> Vec<(usize, f64, f64)> {
    candidates
        .iter()
        .copied()
        .filter(|&j| j != i)
        .filter_map(|j| {
            let angle = poses[i].forward().angle_between(poses[j].forward());
            let d = (poses[i].center() - poses[j].center()).length();
            (angle <= max_angle && d > 1e-9).then_some((j, d, angle))
        })
        .collect()
}

/// Largest entry of |RᵀR − I|.
pub fn orthonormality_error(r: DMat3) -> f64 {
    let d = r.transpose() * r - DMat3::IDENTITY;
    d.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Nearest rotation by Gram–Schmidt on the columns (exact for already orthonormal input).
pub fn orthonormalize(r: DMat3) -> DMat3 {
    let x = r.x_axis.normalize();
    let y = (r.y_axis - x * x.dot(r.y_axis)).normalize();
    let z = x.cross(y);
    DMat3::from_cols(x, y, z)
}

/// Rotation matrix from a unit quaternion (w, x, y, z), Hamilton convention as COLMAP uses.
pub fn quat_to_mat(w: f64, x: f64, y: f64, z: f64) -> DMat3 {
    let q = glam::DQuat::from_xyzw(x, y, z, w).normalize();
    DMat3::from_quat(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_facing_alike_keeps_other_places_looking_the_same_way() {
        let at = |eye: DVec3, target: DVec3| Pose::look_at(eye, target, DVec3::Z).unwrap();
        let poses = [
            at(DVec3::ZERO, DVec3::X),
            at(DVec3::new(0.0, 1.0, 0.0), DVec3::new(1.0, 1.1, 0.0)), // parallel, 1 m aside
            at(DVec3::new(0.0, -2.0, 0.0), DVec3::new(0.0, -3.0, 0.0)), // 90° away
            at(DVec3::ZERO, DVec3::new(1.0, 0.01, 0.0)),              // the same place
            at(DVec3::new(0.0, 0.0, 0.5), DVec3::new(1.0, 0.0, 0.5)), // the same way, 0.5 m up
        ];
        let all = [0, 1, 2, 3, 4];
        let got = views_facing_alike(&poses, &all, 0, 30f64.to_radians());
        let frames: Vec<usize> = got.iter().map(|g| g.0).collect();
        assert_eq!(frames, vec![1, 4]);
        assert!((got[0].1 - 1.0).abs() < 1e-12 && got[0].2 > 0.0 && got[0].2 < 0.2);
        assert!((got[1].1 - 0.5).abs() < 1e-12 && got[1].2 < 1e-12);
        // Only the candidates given are considered.
        assert_eq!(views_facing_alike(&poses, &[0, 2, 3], 0, 30f64.to_radians()), vec![]);
    }

    #[test]
    fn opengl_round_trip() {
        let p = Pose::look_at(DVec3::new(1.0, 2.0, 3.0), DVec3::ZERO, DVec3::Z).unwrap();
        let gl = p.to_c2w(Convention::OpenGl);
        let back = Pose::from_c2w(gl, Convention::OpenGl).unwrap();
        assert!((back.rotation - p.rotation).abs_diff_eq(DMat3::ZERO, 1e-12));
        // In OpenGL the camera looks along its −z column.
        assert!((-gl.z_axis.truncate() - p.forward()).length() < 1e-12);
    }

    #[test]
    fn look_at_points_forward_and_y_down() {
        let p = Pose::look_at(DVec3::new(0.0, -5.0, 0.0), DVec3::ZERO, DVec3::Z).unwrap();
        assert!((p.forward() - DVec3::Y).length() < 1e-12);
        assert!((p.rotation.y_axis - DVec3::NEG_Z).length() < 1e-12);
        assert!((p.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_matrices() {
        let mut m = DMat4::IDENTITY;
        m.x_axis.x = f64::NAN;
        assert_eq!(Pose::from_c2w(m, Convention::OpenCv), Err(PoseError::NotFinite));
        let m = DMat4::from_diagonal(DVec4::new(1.0, 1.0, 0.0, 1.0));
        assert!(matches!(Pose::from_c2w(m, Convention::OpenCv), Err(PoseError::Singular(_))));
        let m = DMat4::from_diagonal(DVec4::new(1.0, 1.0, -1.0, 1.0));
        assert!(matches!(Pose::from_c2w(m, Convention::OpenCv), Err(PoseError::Reflection(_))));
        let m = DMat4::from_diagonal(DVec4::new(2.0, 1.0, 1.0, 1.0));
        assert!(matches!(Pose::from_c2w(m, Convention::OpenCv), Err(PoseError::NotOrthonormal(_))));
    }

    #[test]
    fn w2c_round_trip() {
        let p = Pose::look_at(DVec3::new(0.3, 2.0, -1.0), DVec3::new(0.1, 0.0, 0.2), DVec3::Z).unwrap();
        let (r, t) = p.to_w2c();
        let q = Pose::from_w2c(r, t).unwrap();
        assert!((q.translation - p.translation).length() < 1e-12);
        let x = DVec3::new(0.4, -0.7, 1.1);
        assert!((q.world_to_camera(x) - (r * x + t)).length() < 1e-12);
    }
}
