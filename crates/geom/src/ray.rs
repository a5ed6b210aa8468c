//! Rays through pixel centres.

use crate::{Intrinsics, Pose};
use glam::{DVec2, DVec3};

/// A ray `origin + t·direction`. `direction` is unit length; `z_scale` is the camera-space
/// z of the unit direction, so a z-depth `d` (distance along the optical axis) is reached at
/// `t = d / z_scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: DVec3,
    pub direction: DVec3,
    pub z_scale: f64,
}

impl Ray {
    /// The point at parameter `t`.
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.direction * t
    }

    /// The point at z-depth `depth` (along the camera's optical axis).
    pub fn at_depth(&self, depth: f64) -> DVec3 {
        self.at(depth / self.z_scale)
    }
}

/// The world-space ray through pixel position `pixel` (OpenCV pixel coordinates: the centre
/// of pixel (col, row) is (col + 0.5, row + 0.5)), with lens distortion removed.
pub fn pixel_ray(k: &Intrinsics, pose: &Pose, pixel: DVec2) -> Ray {
    let d_cam = k.pixel_to_camera(pixel);
    let len = d_cam.length();
    Ray { origin: pose.center(), direction: pose.rotation * (d_cam / len), z_scale: 1.0 / len }
}

/// The ray through the centre of pixel (col, row).
pub fn pixel_center_ray(k: &Intrinsics, pose: &Pose, col: u32, row: u32) -> Ray {
    pixel_ray(k, pose, DVec2::new(col as f64 + 0.5, row as f64 + 0.5))
}

/// Every pixel-centre ray of an image in row-major order.
pub fn image_rays(k: &Intrinsics, pose: &Pose) -> Vec<Ray> {
    let mut rays = Vec::with_capacity(k.width as usize * k.height as usize);
    for row in 0..k.height {
        for col in 0..k.width {
            rays.push(pixel_center_ray(k, pose, col, row));
        }
    }
    rays
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Convention;

    #[test]
    fn central_pixel_looks_forward() {
        let k = Intrinsics::pinhole(100.0, 100.0, 50.0, 40.0, 100, 80);
        let pose = Pose::look_at(DVec3::new(0.0, 0.0, 1.0), DVec3::new(3.0, 0.0, 1.0), DVec3::Z).unwrap();
        let r = pixel_ray(&k, &pose, DVec2::new(50.0, 40.0));
        assert!((r.direction - DVec3::X).length() < 1e-12);
        assert!((r.z_scale - 1.0).abs() < 1e-12);
        // Top row points up (OpenCV y down), left column points to the camera's left.
        let top = pixel_center_ray(&k, &pose, 50, 0);
        assert!(top.direction.z > 0.0);
        let _ = Convention::OpenCv;
    }

    #[test]
    fn depth_is_along_the_axis() {
        let k = Intrinsics::pinhole(100.0, 100.0, 50.0, 40.0, 100, 80);
        let pose = Pose::IDENTITY;
        let r = pixel_center_ray(&k, &pose, 3, 70);
        let p = r.at_depth(2.5);
        assert!((p.z - 2.5).abs() < 1e-12);
    }
}
