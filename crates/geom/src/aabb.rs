//! Axis-aligned boxes.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// An axis-aligned box `[min, max]`. An empty box has `min > max` in some axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub min: DVec3,
    pub max: DVec3,
}

impl Aabb {
    /// The empty box (the identity of [`Aabb::union`]).
    pub const EMPTY: Aabb = Aabb { min: DVec3::splat(f64::INFINITY), max: DVec3::splat(f64::NEG_INFINITY) };

    pub fn new(min: DVec3, max: DVec3) -> Self {
        Aabb { min, max }
    }

    /// The box around a centre with half-extents `half`.
    pub fn from_center_half(center: DVec3, half: DVec3) -> Self {
        Aabb { min: center - half, max: center + half }
    }

    /// The smallest box holding all points (empty for no points).
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a DVec3>) -> Self {
        points.into_iter().fold(Aabb::EMPTY, |b, p| b.grow(*p))
    }

    /// A box read from a file must be finite and have volume: `Err` says what is wrong.
    pub fn check_solid(&self) -> Result<(), String> {
        if !(self.min.is_finite() && self.max.is_finite()) {
            return Err(format!("the box {:?} – {:?} is not finite", self.min.to_array(), self.max.to_array()));
        }
        if !(self.min.x < self.max.x && self.min.y < self.max.y && self.min.z < self.max.z) {
            return Err(format!("the box {:?} – {:?} has no volume", self.min.to_array(), self.max.to_array()));
        }
        Ok(())
    }

    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }

    /// The box grown to hold `p`.
    pub fn grow(&self, p: DVec3) -> Self {
        Aabb { min: self.min.min(p), max: self.max.max(p) }
    }

    pub fn union(&self, o: &Aabb) -> Self {
        Aabb { min: self.min.min(o.min), max: self.max.max(o.max) }
    }

    pub fn center(&self) -> DVec3 {
        0.5 * (self.min + self.max)
    }

    pub fn extent(&self) -> DVec3 {
        self.max - self.min
    }

    pub fn diagonal(&self) -> f64 {
        self.extent().length()
    }

    /// The box enlarged by `margin` on every side.
    pub fn padded(&self, margin: f64) -> Self {
        Aabb { min: self.min - DVec3::splat(margin), max: self.max + DVec3::splat(margin) }
    }

    pub fn contains(&self, p: DVec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Parameters `(t_near, t_far)` where the ray enters and leaves the box, clipped to
    /// `t ≥ 0`; `None` when it misses.
    pub fn intersect_ray(&self, origin: DVec3, direction: DVec3) -> Option<(f64, f64)> {
        let inv = direction.recip();
        let t0 = (self.min - origin) * inv;
        let t1 = (self.max - origin) * inv;
        let tmin = t0.min(t1);
        let tmax = t0.max(t1);
        // NaN from 0·∞ (ray on a face plane) must not poison the result: fold explicitly.
        let near = [tmin.x, tmin.y, tmin.z].iter().fold(0.0f64, |a, &b| if b > a { b } else { a });
        let far = [tmax.x, tmax.y, tmax.z].iter().fold(f64::INFINITY, |a, &b| if b < a { b } else { a });
        (near <= far).then_some((near, far))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_box() {
        let b = Aabb::new(DVec3::splat(-1.0), DVec3::splat(1.0));
        let (n, f) = b.intersect_ray(DVec3::new(-3.0, 0.0, 0.0), DVec3::X).unwrap();
        assert!((n - 2.0).abs() < 1e-12 && (f - 4.0).abs() < 1e-12);
        let (n, f) = b.intersect_ray(DVec3::ZERO, DVec3::Y).unwrap();
        assert!(n == 0.0 && (f - 1.0).abs() < 1e-12);
        assert!(b.intersect_ray(DVec3::new(-3.0, 2.0, 0.0), DVec3::X).is_none());
        assert!(Aabb::EMPTY.is_empty());
    }
}
