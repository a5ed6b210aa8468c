//! Pinhole intrinsics with OpenCV radial-tangential distortion, or OpenCV's fisheye model.
//!
//! Pixel coordinates follow the OpenCV convention: the centre of the top-left pixel is at
//! (0.5, 0.5), x grows to the right and y grows downwards. Camera coordinates are OpenCV
//! too: +x right, +y down, +z forward (see [`crate::pose`] for the conversion from
//! OpenGL/Blender poses, which happens once, at load time).

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// OpenCV radial-tangential ("plumb bob") distortion with coefficients `k1 k2 p1 p2`
/// (and `k3`, zero for the formats that do not carry it).
///
/// Distortion maps ideal normalised coordinates (x, y) = (X/Z, Y/Z) to distorted ones:
/// x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²),
/// y_d = y·(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion { k1: 0.0, k2: 0.0, p1: 0.0, p2: 0.0, k3: 0.0 };

    /// True when all coefficients are zero (undistortion is then the identity).
    pub fn is_none(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// True when every coefficient is a finite number.
    pub fn is_finite(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3].iter().all(|v| v.is_finite())
    }

    /// Applies the distortion to ideal normalised image coordinates.
    pub fn distort(&self, p: DVec2) -> DVec2 {
        if self.is_none() {
            return p;
        }
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        DVec2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::distort`] by Newton's method on the 2×2 Jacobian
    /// (a few iterations reach 1e-12 for the distortions real lenses have), falling back to
    /// the fixed-point iteration OpenCV uses when the Jacobian is singular.
    pub fn undistort(&self, pd: DVec2) -> DVec2 {
        if self.is_none() {
            return pd;
        }
        let mut p = pd;
        for _ in 0..20 {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            // d(radial)/dx = (2 k1 + 4 k2 r² + 6 k3 r⁴)·x
            let dr = 2.0 * self.k1 + r2 * (4.0 * self.k2 + 6.0 * self.k3 * r2);
            let f = self.distort(p) - pd;
            if f.length_squared() < 1e-26 {
                break;
            }
            let j00 = radial + dr * x * x + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j01 = dr * x * y + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j10 = dr * x * y + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j11 = radial + dr * y * y + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 || !det.is_finite() {
                // Fixed-point step: x = (x_d - tangential(x)) / radial(x).
                let t = self.distort(p) - p * radial;
                p = (pd - t) / radial;
                continue;
            }
            p -= DVec2::new((j11 * f.x - j01 * f.y) / det, (-j10 * f.x + j00 * f.y) / det);
        }
        p
    }
}

/// OpenCV's fisheye model (`cv::fisheye`; COLMAP's and nerfstudio's `OPENCV_FISHEYE`): an
/// equidistant projection with a polynomial in the angle. A ray at angle θ from the optical
/// axis lands θ_d = θ·(1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸) focal lengths from the principal
/// point, in the direction of its ideal (pinhole) image point. Like [`Distortion`] it maps
/// ideal normalised coordinates (X/Z, Y/Z) to distorted ones, so only rays less than 90°
/// from the axis have an image here: [`Intrinsics::check_plausible`] refuses a camera whose
/// image reaches farther (a field of view of 180° or more).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Fisheye {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub k4: f64,
}

impl Fisheye {
    /// True when every coefficient is a finite number.
    pub fn is_finite(&self) -> bool {
        [self.k1, self.k2, self.k3, self.k4].iter().all(|v| v.is_finite())
    }

    /// The distorted angle θ_d of a ray at angle `theta` from the optical axis.
    pub fn theta_d(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        theta * (1.0 + t2 * (self.k1 + t2 * (self.k2 + t2 * (self.k3 + t2 * self.k4))))
    }

    /// dθ_d/dθ: positive wherever distinct angles land at distinct distances.
    fn theta_d_slope(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        1.0 + t2 * (3.0 * self.k1 + t2 * (5.0 * self.k2 + t2 * (7.0 * self.k3 + t2 * 9.0 * self.k4)))
    }

    /// The angle whose distorted angle is `theta_d`, in [0, π/2); `None` when no angle below
    /// 90° reaches it. Newton's method kept inside a bracket (bisection where a step would
    /// leave it), so a profile that flattens does not throw it off.
    pub fn theta(&self, theta_d: f64) -> Option<f64> {
        if !(theta_d >= 0.0) {
            return None;
        }
        let (mut lo, mut hi) = (0.0, std::f64::consts::FRAC_PI_2);
        if self.theta_d(hi) < theta_d {
            return None;
        }
        let mut t = theta_d.min(0.5 * hi);
        for _ in 0..100 {
            let f = self.theta_d(t) - theta_d;
            if f.abs() < 1e-15 {
                break;
            }
            if f < 0.0 {
                lo = t;
            } else {
                hi = t;
            }
            let step = t - f / self.theta_d_slope(t);
            t = if step > lo && step < hi { step } else { 0.5 * (lo + hi) };
            if hi - lo < 1e-15 {
                break;
            }
        }
        (t < std::f64::consts::FRAC_PI_2).then_some(t)
    }

    /// Applies the model to ideal normalised image coordinates.
    pub fn distort(&self, p: DVec2) -> DVec2 {
        let r = p.length();
        if r < 1e-15 {
            return p;
        }
        p * (self.theta_d(r.atan()) / r)
    }

    /// Inverts [`Fisheye::distort`]; NaN where no ray less than 90° from the axis lands.
    pub fn undistort(&self, pd: DVec2) -> DVec2 {
        let rd = pd.length();
        if rd < 1e-15 {
            return pd;
        }
        match self.theta(rd) {
            Some(t) => pd * (t.tan() / rd),
            None => DVec2::NAN,
        }
    }
}

/// The most [`Intrinsics::check_plausible`] lets a distortion scale the distance from the
/// principal point at the image border, either way. Strong wide-angle lenses in OpenCV's
/// model stay within about 1.5 (a fisheye is another model).
pub const MAX_DISTORTION_SCALE: f64 = 4.0;

/// The field of view [`Intrinsics::check_plausible`] accepts along each image axis,
/// degrees: from a long telephoto lens to a strong rectilinear wide-angle (wider views are
/// fisheyes, whose own model has its own check).
pub const PINHOLE_FOV_DEG: (f64, f64) = (0.1, 160.0);

/// Pinhole intrinsics of one image, in pixels, with the image size they belong to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    #[serde(default)]
    pub distortion: Distortion,
    /// OpenCV's fisheye model, for fisheye cameras: it then takes the place of the pinhole
    /// projection and its `distortion`, which must be none ([`Intrinsics::validate`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fisheye: Option<Fisheye>,
}

impl Intrinsics {
    /// Intrinsics without distortion.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        Intrinsics { fx, fy, cx, cy, width, height, distortion: Distortion::NONE, fisheye: None }
    }

    /// True for an ideal pinhole camera: no distortion of either model, so the formats that
    /// store only `fx fy cx cy` can hold it.
    pub fn is_pinhole(&self) -> bool {
        self.distortion.is_none() && self.fisheye.is_none()
    }

    /// Intrinsics from a horizontal field of view (radians), principal point at the centre,
    /// square pixels: the NeRF-synthetic `camera_angle_x` convention.
    pub fn from_fov_x(fov_x: f64, width: u32, height: u32) -> Self {
        let f = 0.5 * width as f64 / (0.5 * fov_x).tan();
        Self::pinhole(f, f, 0.5 * width as f64, 0.5 * height as f64, width, height)
    }

    /// Checks that focal lengths are positive and finite, the size non-zero and every
    /// number finite; returns a description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("image size is {}×{}", self.width, self.height));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(format!("{name} is {v}"));
            }
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(format!("focal length must be positive (fx = {}, fy = {})", self.fx, self.fy));
        }
        if !self.distortion.is_finite() {
            return Err("distortion coefficients are not finite".to_string());
        }
        match self.fisheye {
            Some(f) if !f.is_finite() => Err("fisheye coefficients are not finite".to_string()),
            Some(_) if !self.distortion.is_none() => {
                Err("a fisheye camera cannot also have radial-tangential distortion".to_string())
            }
            _ => Ok(()),
        }
    }

    /// Checks what [`Intrinsics::validate`] cannot, what no real camera has: a principal
    /// point outside the image, and a distortion beyond what a lens does within it. Along
    /// the image border, every pixel must be reached by a ray (the undistortion converges),
    /// the distortion may scale the distance from the principal point by at most
    /// [`MAX_DISTORTION_SCALE`] either way, and the radial profile must not fold back
    /// (two rays onto one pixel) anywhere out to the border; for a fisheye, the same of its
    /// angle profile, and every border pixel less than 90° from the optical axis. Returns the
    /// first problem.
    pub fn check_plausible(&self) -> Result<(), String> {
        let (w, h) = (self.width as f64, self.height as f64);
        if !(0.0..=w).contains(&self.cx) || !(0.0..=h).contains(&self.cy) {
            return Err(format!(
                "the principal point (cx, cy) = ({}, {}) lies outside the {}×{} image",
                self.cx, self.cy, self.width, self.height
            ));
        }
        let (lo, hi) = PINHOLE_FOV_DEG;
        for (axis, size, f) in [("horizontal", w, self.fx), ("vertical", h, self.fy)] {
            let fov = 2.0 * (0.5 * size / f).atan().to_degrees();
            let wide_ok = self.fisheye.is_some() || fov <= hi;
            if !(fov >= lo && wide_ok) {
                return Err(format!(
                    "the focal lengths (fx, fy) = ({}, {}) give a {axis} field of view of {fov:.3}° over {size} pixels; \
                     a camera's is between {lo}° and {hi}° (focal lengths are in pixels)",
                    self.fx, self.fy
                ));
            }
        }
        if let Some(f) = &self.fisheye {
            return self.check_plausible_fisheye(f);
        }
        let d = &self.distortion;
        if d.is_none() {
            return Ok(());
        }
        let coeffs = format!("k1 {} k2 {} p1 {} p2 {} k3 {}", d.k1, d.k2, d.p1, d.p2, d.k3);
        let beyond = |what: String| Err(format!("the distortion ({coeffs}) is beyond what a lens does: {what}"));
        let mut r_max: f64 = 0.0;
        for (u, v) in self.border_pixels() {
            let pd = DVec2::new((u - self.cx) / self.fx, (v - self.cy) / self.fy);
            let p = d.undistort(pd);
            let back = d.distort(p);
            if !p.is_finite() || (back - pd).length() > 1e-6 * pd.length().max(1.0) {
                return beyond(format!("no ray reaches pixel ({u}, {v})"));
            }
            let (rd, r) = (pd.length(), p.length());
            if rd > 1e-9 && r > 1e-12 {
                let scale = rd / r;
                if !(1.0 / MAX_DISTORTION_SCALE..=MAX_DISTORTION_SCALE).contains(&scale) {
                    return beyond(format!(
                        "it scales the distance from the principal point by {scale:.3} at pixel ({u}, {v}) \
                         (a lens: between 1/{MAX_DISTORTION_SCALE} and {MAX_DISTORTION_SCALE})"
                    ));
                }
            }
            r_max = r_max.max(r);
        }
        // d/dr of r·(1 + k1 r² + k2 r⁴ + k3 r⁶) must stay positive out to the border.
        for i in 1..=64 {
            let r2 = (r_max * i as f64 / 64.0).powi(2);
            if 1.0 + r2 * (3.0 * d.k1 + r2 * (5.0 * d.k2 + r2 * 7.0 * d.k3)) <= 0.0 {
                return beyond(format!(
                    "its radial profile folds back within the image (at {:.3} of the focal length from the \
                     principal point), so two rays would reach one pixel",
                    r2.sqrt()
                ));
            }
        }
        Ok(())
    }

    /// Positions along the image border: 16 steps along each side, corners included.
    fn border_pixels(&self) -> impl Iterator<Item = (f64, f64)> {
        let (w, h) = (self.width as f64, self.height as f64);
        let steps = 16;
        (0..=steps).flat_map(move |i| {
            let t = i as f64 / steps as f64;
            [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)]
        })
    }

    /// [`Intrinsics::check_plausible`] for a fisheye: out to the farthest border pixel, the
    /// angle of the rays must stay below 90°, the profile θ_d(θ) must rise (no two rays onto
    /// one pixel), and its polynomial factor θ_d/θ must stay within [`MAX_DISTORTION_SCALE`]
    /// either way.
    fn check_plausible_fisheye(&self, f: &Fisheye) -> Result<(), String> {
        let coeffs = format!("k1 {} k2 {} k3 {} k4 {}", f.k1, f.k2, f.k3, f.k4);
        let rd_max = self
            .border_pixels()
            .map(|(u, v)| DVec2::new((u - self.cx) / self.fx, (v - self.cy) / self.fy).length())
            .fold(0.0, f64::max);
        let steps = 256;
        for i in 1..=steps {
            let theta = std::f64::consts::FRAC_PI_2 * i as f64 / steps as f64;
            if f.theta_d_slope(theta) <= 0.0 {
                return Err(format!(
                    "the fisheye profile ({coeffs}) folds back at {:.1}° from the optical axis, within the image, \
                     so two rays would reach one pixel",
                    theta.to_degrees()
                ));
            }
            let factor = f.theta_d(theta) / theta;
            if !(1.0 / MAX_DISTORTION_SCALE..=MAX_DISTORTION_SCALE).contains(&factor) {
                return Err(format!(
                    "the fisheye distortion ({coeffs}) is beyond what a lens does: it scales the angle by \
                     {factor:.3} at {:.1}° from the optical axis (a lens: between 1/{MAX_DISTORTION_SCALE} and \
                     {MAX_DISTORTION_SCALE})",
                    theta.to_degrees()
                ));
            }
            if f.theta_d(theta) >= rd_max {
                return Ok(());
            }
        }
        Err(format!(
            "the fisheye image ({coeffs}, {}×{} with fx {} fy {}) reaches 90° or more from the optical axis \
             (a field of view of 180° or more), which rays through a pinhole image plane cannot represent; \
             crop the images to a narrower field of view",
            self.width, self.height, self.fx, self.fy
        ))
    }

    /// The same camera for an image binned by `factor` in each direction (e.g.
    /// `factor = 2` halves the resolution), as the loaders bin it: each new pixel is the
    /// mean of a `factor × factor` block counted from the top-left corner, and the pixels
    /// beyond the last whole block are dropped (the size is rounded down). New pixel `j`
    /// covers old pixels `[j·f, (j+1)·f)`, so its centre `j + 0.5` is the old position
    /// `(j + 0.5)·f`: every pixel coordinate is divided by exactly `factor`, and so are the
    /// focal lengths and the principal point, whatever is cropped at the right and bottom.
    pub fn downscaled(&self, factor: u32) -> Self {
        if factor <= 1 {
            return *self;
        }
        let f = factor as f64;
        Intrinsics {
            fx: self.fx / f,
            fy: self.fy / f,
            cx: self.cx / f,
            cy: self.cy / f,
            width: (self.width / factor).max(1),
            height: (self.height / factor).max(1),
            distortion: self.distortion,
            fisheye: self.fisheye,
        }
    }

    /// Projects a point in camera coordinates (OpenCV) to pixel coordinates, applying the
    /// distortion. Returns `None` for points at or behind the camera plane.
    pub fn project(&self, p_cam: DVec3) -> Option<DVec2> {
        if p_cam.z <= 1e-12 {
            return None;
        }
        let ideal = DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        let n = match &self.fisheye {
            Some(f) => f.distort(ideal),
            None => self.distortion.distort(ideal),
        };
        Some(DVec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy))
    }

    /// True when pixel coordinates `p` lie inside the image.
    pub fn contains(&self, p: DVec2) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width as f64 && p.y < self.height as f64
    }

    /// The ideal (undistorted) normalised coordinates of a pixel position.
    pub fn undistort_pixel(&self, pixel: DVec2) -> DVec2 {
        let pd = DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        match &self.fisheye {
            Some(f) => f.undistort(pd),
            None => self.distortion.undistort(pd),
        }
    }

    /// Direction in camera coordinates (z = 1, not normalised) through a pixel position.
    pub fn pixel_to_camera(&self, pixel: DVec2) -> DVec3 {
        let n = self.undistort_pixel(pixel);
        DVec3::new(n.x, n.y, 1.0)
    }

    /// Direction in camera coordinates (z = 1) through the centre of pixel (col, row).
    pub fn pixel_center_to_camera(&self, col: u32, row: u32) -> DVec3 {
        self.pixel_to_camera(DVec2::new(col as f64 + 0.5, row as f64 + 0.5))
    }

    /// 3×3 calibration matrix K, row-major.
    pub fn k_matrix(&self) -> [[f64; 3]; 3] {
        [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let d = Distortion { k1: -0.28, k2: 0.07, p1: 1e-3, p2: -5e-4, k3: 0.0 };
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.6, 0.6)] {
            let p = DVec2::new(x, y);
            let back = d.undistort(d.distort(p));
            assert!((back - p).length() < 1e-10, "{p:?} -> {back:?}");
        }
    }

    #[test]
    fn project_inverts_pixel_ray() {
        let mut k = Intrinsics::pinhole(500.0, 510.0, 320.5, 240.25, 640, 480);
        k.distortion = Distortion { k1: 0.05, k2: -0.01, p1: 2e-4, p2: 1e-4, k3: 0.0 };
        let d = k.pixel_center_to_camera(17, 401);
        let p = k.project(d * 3.0).unwrap();
        assert!((p - DVec2::new(17.5, 401.5)).length() < 1e-8);
    }

    #[test]
    fn downscale_keeps_pixel_centres() {
        let k = Intrinsics::pinhole(800.0, 800.0, 400.0, 400.0, 800, 800);
        let h = k.downscaled(2);
        assert_eq!((h.width, h.height), (400, 400));
        // The corner of the image maps to the corner.
        let a = k.pixel_to_camera(DVec2::new(800.0, 800.0));
        let b = h.pixel_to_camera(DVec2::new(400.0, 400.0));
        assert!((a - b).length() < 1e-12);
    }

    #[test]
    fn implausible_principal_points_and_distortions_are_refused() {
        let k = Intrinsics::pinhole(45.7, 45.7, 32.0, 24.0, 64, 48);
        assert!(k.check_plausible().is_ok());
        let e = Intrinsics { cx: -5000.0, ..k }.check_plausible().unwrap_err();
        assert!(e.contains("principal point") && e.contains("-5000") && e.contains("64×48"), "{e}");
        assert!(Intrinsics { cy: 49.0, ..k }.check_plausible().is_err());
        // Focal lengths of no camera: a field of view of 0° or of nearly 180°.
        let e = Intrinsics { fx: 1e30, ..k }.check_plausible().unwrap_err();
        assert!(e.contains("horizontal field of view"), "{e}");
        let e = Intrinsics { fy: 1e-30, ..k }.check_plausible().unwrap_err();
        assert!(e.contains("vertical field of view"), "{e}");
        assert!(Intrinsics { fx: 3.0, fy: 3.0, ..k }.check_plausible().is_err());
        assert!(Intrinsics { fx: 2000.0, fy: 2000.0, ..k }.check_plausible().is_ok());
        // Real lenses: a strong wide-angle and a mild one, with tangential terms.
        for d in [
            Distortion { k1: -0.28, k2: 0.07, p1: 1e-3, p2: -5e-4, k3: 0.0 },
            Distortion { k1: 0.05, k2: -0.01, p1: 2e-4, p2: 1e-4, k3: 0.0 },
        ] {
            let mut k = Intrinsics::pinhole(500.0, 510.0, 320.5, 240.25, 640, 480);
            k.distortion = d;
            assert!(k.check_plausible().is_ok(), "{d:?}: {:?}", k.check_plausible());
        }
        for (d, what) in [
            (Distortion { k1: 1e6, ..Distortion::NONE }, "scales the distance"),
            (Distortion { k1: -1e6, ..Distortion::NONE }, "no ray reaches"),
            (Distortion { k1: -0.9, ..Distortion::NONE }, "no ray reaches"),
        ] {
            let e = Intrinsics { distortion: d, ..k }.check_plausible().unwrap_err();
            assert!(e.contains("beyond what a lens does") && e.contains(what), "{d:?}: {e}");
        }
        // r(1 − 2r² + 1.5r⁴) falls between r = 0.49 and 0.75: every border pixel of this
        // image (0.85 to 1.2 focal lengths out) is reached beyond the fold, whose inside
        // would be seen twice.
        let folded = Intrinsics {
            distortion: Distortion { k1: -2.0, k2: 1.5, ..Distortion::NONE },
            ..Intrinsics::pinhole(37.65, 37.65, 32.0, 32.0, 64, 64)
        };
        let e = folded.check_plausible().unwrap_err();
        assert!(e.contains("folds back"), "{e}");
    }

    /// A factor that does not divide the size: 64 × 48 by 3 keeps the 63 × 48 pixels of
    /// 21 × 16 whole blocks from the top-left corner. Pixel coordinates, focal lengths and
    /// the principal point all scale by exactly 1/3 (they were scaled by the size ratio,
    /// 21/64 across and 16/48 down: fx 14.77 where 15 is right, cx 10.5 where 32/3 is).
    #[test]
    fn downscale_by_a_factor_that_does_not_divide_the_size() {
        let k = Intrinsics::pinhole(45.0, 45.0, 32.0, 24.0, 64, 48);
        let h = k.downscaled(3);
        assert_eq!((h.width, h.height), (21, 16));
        assert_eq!((h.fx, h.fy, h.cx, h.cy), (15.0, 15.0, 32.0 / 3.0, 8.0));
        // The centre of binned pixel (20, 15) is the centre of old block [60, 63) × [45, 48),
        // old position (61.5, 46.5): the same ray.
        let a = k.pixel_to_camera(DVec2::new(61.5, 46.5));
        let b = h.pixel_to_camera(DVec2::new(20.5, 15.5));
        assert!((a - b).length() < 1e-12, "{a} vs {b}");
    }

    /// A fisheye of about 150° across: a strong barrel profile, as wide-angle action cameras have.
    fn fisheye() -> Intrinsics {
        Intrinsics {
            fisheye: Some(Fisheye { k1: -0.03, k2: 0.004, k3: -0.001, k4: 0.0002 }),
            ..Intrinsics::pinhole(410.0, 412.0, 401.5, 299.0, 800, 600)
        }
    }

    #[test]
    fn fisheye_undistort_inverts_distort_and_follows_the_equidistant_law() {
        let f = fisheye().fisheye.unwrap();
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-1.5, 0.4), (2.0, 2.5), (1e-9, 0.0)] {
            let p = DVec2::new(x, y);
            let back = f.undistort(f.distort(p));
            assert!((back - p).length() < 1e-9 * p.length().max(1.0), "{p:?} -> {back:?}");
        }
        // Without coefficients, the distance from the principal point is the angle itself.
        let plain = Fisheye::default();
        let theta = 70f64.to_radians();
        let d = plain.distort(DVec2::new(theta.tan(), 0.0));
        assert!((d.x - theta).abs() < 1e-12, "{d}");
        assert!(plain.undistort(DVec2::new(2.0, 0.0)).is_nan(), "2 rad is beyond 90°");
    }

    #[test]
    fn fisheye_project_inverts_pixel_ray_and_downscales() {
        let k = fisheye();
        assert!(k.validate().is_ok() && k.check_plausible().is_ok(), "{:?}", k.check_plausible());
        assert!(!k.is_pinhole());
        for (col, row) in [(0, 0), (17, 401), (799, 599), (400, 300)] {
            let d = k.pixel_center_to_camera(col, row);
            let p = k.project(d * 3.0).unwrap();
            assert!((p - DVec2::new(col as f64 + 0.5, row as f64 + 0.5)).length() < 1e-7, "{col} {row}: {p}");
        }
        // The corner of the image is about 73° from the axis: far wider than a pinhole's
        // atan(500 / 410) = 51°.
        let corner = k.pixel_to_camera(DVec2::new(0.0, 0.0));
        let angle = corner.truncate().length().atan().to_degrees();
        assert!((70.0..80.0).contains(&angle), "{angle}");
        let h = k.downscaled(2);
        assert_eq!(h.fisheye, k.fisheye);
        let b = h.pixel_to_camera(DVec2::new(0.0, 0.0));
        assert!((corner - b).length() < 1e-9);
    }

    #[test]
    fn implausible_fisheyes_are_refused() {
        let k = fisheye();
        let mut both = k;
        both.distortion.k1 = 0.1;
        assert!(both.validate().unwrap_err().contains("cannot also have"));
        // Half a diagonal of 500 px at fx 150: 3.3 rad from the axis, beyond 90°.
        let wide = Intrinsics { fx: 150.0, fy: 150.0, ..k };
        let e = wide.check_plausible().unwrap_err();
        assert!(e.contains("180°") && e.contains("90°"), "{e}");
        let folded = Intrinsics { fisheye: Some(Fisheye { k1: -0.6, ..Fisheye::default() }), ..k };
        let e = folded.check_plausible().unwrap_err();
        assert!(e.contains("folds back"), "{e}");
        let absurd = Intrinsics { fisheye: Some(Fisheye { k1: 50.0, ..Fisheye::default() }), ..k };
        let e = absurd.check_plausible().unwrap_err();
        assert!(e.contains("beyond what a lens does"), "{e}");
        let nan = Intrinsics { fisheye: Some(Fisheye { k4: f64::NAN, ..Fisheye::default() }), ..k };
        assert!(nan.validate().unwrap_err().contains("not finite"));
    }

    #[test]
    fn fov_x_gives_the_nerf_focal() {
        let k = Intrinsics::from_fov_x(0.6911112070083618, 800, 800);
        assert!((k.fx - 1111.1110311937682).abs() < 1e-6);
    }
}
