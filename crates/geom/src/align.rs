//! Similarity alignment of two point sets (scale, rotation, translation) by Horn's
//! closed-form quaternion method: the rotation is the eigenvector of the largest
//! eigenvalue of a symmetric 4×4 matrix built from the centred cross-covariance, found
//! here by Jacobi rotations. Used to compare camera centres posed by structure from
//! motion (arbitrary frame and scale) with a dataset's own poses.

use glam::{DMat3, DQuat, DVec3};

/// `x ↦ scale · rotation · x + translation`.
#[derive(Clone, Copy, Debug)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: DQuat,
    pub translation: DVec3,
}

impl Similarity {
    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.scale * (self.rotation * x) + self.translation
    }
}

/// The similarity that maps `src` onto `dst` with the least squared error, or `None` when
/// the sets differ in length, hold fewer than three points, or `src` has no extent.
pub fn fit_similarity(src: &[DVec3], dst: &[DVec3]) -> Option<Similarity> {
    if src.len() != dst.len() || src.len() < 3 {
        return None;
    }
    let n = src.len() as f64;
    let cs = src.iter().copied().sum::<DVec3>() / n;
    let cd = dst.iter().copied().sum::<DVec3>() / n;
    let spread_src: f64 = src.iter().map(|p| (*p - cs).length_squared()).sum();
    let spread_dst: f64 = dst.iter().map(|p| (*p - cd).length_squared()).sum();
    if !(spread_src > 0.0) || !spread_src.is_finite() || !spread_dst.is_finite() {
        return None;
    }
    // Cross-covariance S[a][b] = Σ (src - cs)_a (dst - cd)_b.
    let mut s = [[0.0f64; 3]; 3];
    for (p, q) in src.iter().zip(dst) {
        let (a, b) = ((*p - cs).to_array(), (*q - cd).to_array());
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let horn = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = largest_eigenvector(horn);
    let rotation = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    // The scale that minimises the residual for this rotation: Σ dst'·R src' / Σ |src'|².
    let r = DMat3::from_quat(rotation);
    let aligned: f64 = src.iter().zip(dst).map(|(p, q)| (*q - cd).dot(r * (*p - cs))).sum();
    let scale = aligned / spread_src;
    let translation = cd - scale * (rotation * cs);
    Some(Similarity { scale, rotation, translation })
}

/// The unit eigenvector of the largest eigenvalue of a symmetric 4×4 matrix (cyclic Jacobi).
fn largest_eigenvector(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0f64; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..50 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..3 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let best = (0..4).max_by(|&i, &j| a[i][i].total_cmp(&a[j][j])).unwrap_or(0);
    [v[0][best], v[1][best], v[2][best], v[3][best]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_similarity_exactly() {
        let truth = Similarity {
            scale: 2.7,
            rotation: DQuat::from_axis_angle(DVec3::new(0.3, -1.0, 0.5).normalize(), 2.1),
            translation: DVec3::new(-4.0, 1.5, 9.0),
        };
        let src: Vec<DVec3> = (0..20)
            .map(|i| {
                let t = i as f64;
                DVec3::new((t * 0.7).sin() * 3.0, (t * 1.3).cos(), t * 0.1 - 1.0)
            })
            .collect();
        let dst: Vec<DVec3> = src.iter().map(|&p| truth.apply(p)).collect();
        let fit = fit_similarity(&src, &dst).unwrap();
        assert!((fit.scale - truth.scale).abs() < 1e-9, "scale {}", fit.scale);
        for v in [DVec3::X, DVec3::Y, DVec3::Z] {
            assert!((fit.rotation * v - truth.rotation * v).length() < 1e-9, "{:?}", fit.rotation);
        }
        assert!((fit.translation - truth.translation).length() < 1e-8);
    }

    #[test]
    fn recovers_a_half_turn_and_a_reflection_free_fit() {
        // A rotation by π (the quaternion's scalar part is zero) is the Jacobi solver's
        // hardest case: the largest eigenvalue's vector has no w component.
        let rotation = DQuat::from_axis_angle(DVec3::Z, std::f64::consts::PI);
        let src = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(1.0, 2.0, 3.0)];
        let dst: Vec<DVec3> = src.iter().map(|&p| rotation * p).collect();
        let fit = fit_similarity(&src, &dst).unwrap();
        for (p, q) in src.iter().zip(&dst) {
            assert!((fit.apply(*p) - *q).length() < 1e-9);
        }
    }

    #[test]
    fn refuses_degenerate_input() {
        assert!(fit_similarity(&[DVec3::ZERO; 5], &[DVec3::X; 5]).is_none());
        assert!(fit_similarity(&[DVec3::X, DVec3::Y], &[DVec3::X, DVec3::Y]).is_none());
        assert!(fit_similarity(&[DVec3::X; 3], &[DVec3::X; 4]).is_none());
    }
}
