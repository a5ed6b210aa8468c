//! The scene normalisation: a similarity transform from the dataset's world frame into the
//! normalised frame where fields are trained (the region of interest inside [-1, 1]³).
//!
//! `x_norm = scale · (x_world − center)`. It is stored with every artefact, so meshes and
//! depths can be written back in world units (metres for rooms).

use crate::Aabb;
use glam::{DMat4, DVec3};
use serde::{Deserialize, Serialize};

/// World ↔ normalised frame, a uniform scale about a centre (no rotation, so axes and
/// handedness are those of the dataset).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// World point that maps to the origin.
    pub center: DVec3,
    /// Normalised units per world unit.
    pub scale: f64,
}

impl Normalization {
    pub const IDENTITY: Normalization = Normalization { center: DVec3::ZERO, scale: 1.0 };

    /// A normalisation read from a file must have a finite centre and a finite scale above
    /// zero: `Err` says what is wrong.
    pub fn check(&self) -> Result<(), String> {
        if !(self.center.is_finite() && self.scale.is_finite() && self.scale > 0.0) {
            return Err(format!(
                "the normalisation (centre {:?}, scale {}) needs a finite centre and a finite scale above 0",
                self.center.to_array(),
                self.scale
            ));
        }
        Ok(())
    }

    /// The transform that maps `roi` (world) into the cube `[-1, 1]³`, its longest side
    /// spanning `2 / (1 + margin)`: a margin of 0.1 leaves 10 % free space around it.
    pub fn fit_box(roi: &Aabb, margin: f64) -> Self {
        let half = 0.5 * roi.extent().max_element();
        let scale = if half > 0.0 && half.is_finite() { 1.0 / (half * (1.0 + margin)) } else { 1.0 };
        Normalization { center: roi.center(), scale }
    }

    pub fn to_normalized(&self, p_world: DVec3) -> DVec3 {
        (p_world - self.center) * self.scale
    }

    pub fn to_world(&self, p_norm: DVec3) -> DVec3 {
        p_norm / self.scale + self.center
    }

    /// A length (or depth) in world units expressed in normalised units.
    pub fn length_to_normalized(&self, l: f64) -> f64 {
        l * self.scale
    }

    pub fn length_to_world(&self, l: f64) -> f64 {
        l / self.scale
    }

    pub fn box_to_normalized(&self, b: &Aabb) -> Aabb {
        Aabb::new(self.to_normalized(b.min), self.to_normalized(b.max))
    }

    pub fn box_to_world(&self, b: &Aabb) -> Aabb {
        Aabb::new(self.to_world(b.min), self.to_world(b.max))
    }

    /// The 4×4 matrix taking world to normalised coordinates.
    pub fn world_to_normalized_matrix(&self) -> DMat4 {
        DMat4::from_scale(DVec3::splat(self.scale)) * DMat4::from_translation(-self.center)
    }

    /// The 4×4 matrix taking normalised to world coordinates (the MonoSDF `scale_mat`).
    pub fn normalized_to_world_matrix(&self) -> DMat4 {
        DMat4::from_translation(self.center) * DMat4::from_scale(DVec3::splat(1.0 / self.scale))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_fit() {
        let roi = Aabb::new(DVec3::new(-2.0, 1.0, 0.0), DVec3::new(4.0, 3.0, 2.5));
        let n = Normalization::fit_box(&roi, 0.0);
        let b = n.box_to_normalized(&roi);
        assert!((b.max.x - 1.0).abs() < 1e-12 && (b.min.x + 1.0).abs() < 1e-12);
        let p = DVec3::new(0.3, -7.0, 2.0);
        assert!((n.to_world(n.to_normalized(p)) - p).length() < 1e-12);
        let m = n.world_to_normalized_matrix() * n.normalized_to_world_matrix();
        assert!(m.abs_diff_eq(DMat4::IDENTITY, 1e-12));
        assert!((n.world_to_normalized_matrix().transform_point3(p) - n.to_normalized(p)).length() < 1e-12);
    }
}
