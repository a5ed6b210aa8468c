//! Voxel down-sampling of a point set: one point per occupied voxel, the centroid of the
//! points in it, as Open3D's `PointCloud::voxel_down_sample` (which MonoSDF's ScanNet
//! evaluation calls with 2 cm).
//!
//! Open3D's grid starts half a voxel below the points' minimum corner
//! (`min_bound − voxel/2`), and a point falls in voxel `floor((p − origin) / voxel)`; we use
//! the same origin, so the same points share a voxel. Normals, when given, are averaged
//! per voxel too (and renormalised, where Open3D leaves the average unnormalised). Open3D
//! returns voxels in hash-map order; ours come sorted by voxel index, so results are
//! reproducible. Each output point also names its *representative*: the lowest-index input
//! point of its voxel, through which per-point attributes such as labels are carried.
//!
//! ```
//! use eval::voxel::voxel_down_sample;
//! let pts = [[0.0, 0.0, 0.0], [0.004, 0.0, 0.0], [0.05, 0.0, 0.0]];
//! let d = voxel_down_sample(&pts, None, 0.02).unwrap();
//! assert_eq!(d.points.len(), 2);
//! assert!((d.points[0][0] - 0.002).abs() < 1e-7);
//! assert_eq!(d.representative, vec![0, 2]);
//! ```

use crate::EvalError;
use rayon::prelude::*;

/// Voxel indices are packed in 21 bits per axis.
const AXIS_BITS: u32 = 21;

/// The result of [`voxel_down_sample`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Downsampled {
    /// Centroid of each occupied voxel.
    pub points: Vec<[f32; 3]>,
    /// Average unit normal of each voxel (when normals were given; zero where they cancel).
    pub normals: Option<Vec<[f32; 3]>>,
    /// Lowest input index among each voxel's points.
    pub representative: Vec<u32>,
}

/// One point per occupied voxel of edge `voxel`: the centroid of its points. Non-finite
/// points are dropped. Fails for a voxel so small that the grid would need more than 2²¹
/// cells along an axis.
pub fn voxel_down_sample(
    points: &[[f32; 3]],
    normals: Option<&[[f32; 3]]>,
    voxel: f64,
) -> Result<Downsampled, EvalError> {
    if !voxel.is_finite() || voxel <= 0.0 {
        return Err(EvalError::InvalidParameter {
            name: "voxel",
            msg: format!("must be a positive length, got {voxel}"),
        });
    }
    let finite = |p: &[f32; 3]| p.iter().all(|c| c.is_finite());
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in points.iter().filter(|p| finite(p)) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k] as f64);
            hi[k] = hi[k].max(p[k] as f64);
        }
    }
    if lo[0] > hi[0] {
        return Ok(Downsampled { normals: normals.map(|_| Vec::new()), ..Default::default() });
    }
    let origin = lo.map(|l| l - 0.5 * voxel);
    let cells = (0..3).map(|k| ((hi[k] - origin[k]) / voxel).floor()).fold(0.0f64, f64::max);
    if cells >= (1u64 << AXIS_BITS) as f64 {
        return Err(EvalError::InvalidParameter {
            name: "voxel",
            msg: format!(
                "a voxel of {voxel} needs {cells:.0} cells along the points' longest side (at most {}); use a larger voxel",
                (1u64 << AXIS_BITS) - 1
            ),
        });
    }
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .filter(|(_, p)| finite(p))
        .map(|(i, p)| {
            let mut key = 0u64;
            for k in 0..3 {
                let c = ((p[k] as f64 - origin[k]) / voxel).floor() as u64;
                key |= c << (AXIS_BITS * k as u32);
            }
            (key, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    // Start of each run of equal keys.
    let starts: Vec<usize> =
        (0..keyed.len()).into_par_iter().filter(|&i| i == 0 || keyed[i].0 != keyed[i - 1].0).collect();
    let run = |r: usize| {
        let s = starts[r];
        let e = if r + 1 < starts.len() { starts[r + 1] } else { keyed.len() };
        &keyed[s..e]
    };
    let out_points: Vec<[f32; 3]> = (0..starts.len())
        .into_par_iter()
        .map(|r| {
            let group = run(r);
            let mut s = [0.0f64; 3];
            for &(_, i) in group {
                for k in 0..3 {
                    s[k] += points[i as usize][k] as f64;
                }
            }
            s.map(|c| (c / group.len() as f64) as f32)
        })
        .collect();
    let out_normals = normals.map(|ns| {
        (0..starts.len())
            .into_par_iter()
            .map(|r| {
                let mut s = [0.0f64; 3];
                for &(_, i) in run(r) {
                    if let Some(n) = ns.get(i as usize) {
                        for k in 0..3 {
                            s[k] += n[k] as f64;
                        }
                    }
                }
                let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                if l > 0.0 {
                    s.map(|c| (c / l) as f32)
                } else {
                    [0.0; 3]
                }
            })
            .collect()
    });
    // Sorting by (key, index) puts each voxel's lowest index first.
    let representative = starts.par_iter().map(|&s| keyed[s].1).collect();
    Ok(Downsampled { points: out_points, normals: out_normals, representative })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_per_voxel_with_open3d_origin() {
        // Minimum x is 0, so the grid origin is −0.5 voxel: cells are [−0.5, 0.5), [0.5, 1.5)…
        // in voxel units. 0.45 and −0.0 share the first cell; 0.55 starts the second.
        let v = 1.0;
        let pts = [[0.0, 0.0, 0.0], [0.45, 0.0, 0.0], [0.55, 0.0, 0.0], [1.2, 0.0, 0.0]];
        let d = voxel_down_sample(&pts, None, v).unwrap();
        assert_eq!(d.points.len(), 2);
        assert!((d.points[0][0] - 0.225).abs() < 1e-6);
        assert!((d.points[1][0] - 0.875).abs() < 1e-6);
        assert_eq!(d.representative, vec![0, 2]);
    }

    #[test]
    fn grid_of_points_keeps_one_per_cell() {
        // 10×10×10 points at 1 cm spacing, voxels of 2.5 cm. The grid starts at −1.25 cm,
        // so cell walls fall at 1.25, 3.75, 6.25 and 8.75 cm: per axis the cells hold
        // points {0,1}, {2,3}, {4,5,6}, {7,8}, {9}, i.e. 5 cells, none near a wall.
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..10 {
                    pts.push([i as f32 * 0.01, j as f32 * 0.01, k as f32 * 0.01]);
                }
            }
        }
        let d = voxel_down_sample(&pts, None, 0.025).unwrap();
        assert_eq!(d.points.len(), 5 * 5 * 5);
    }

    #[test]
    fn normals_are_averaged_and_bad_input_is_handled() {
        let pts = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
        let ns = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let d = voxel_down_sample(&pts, Some(&ns), 1.0).unwrap();
        let n = d.normals.unwrap()[0];
        assert!((n[0] - 0.70710677).abs() < 1e-6 && (n[1] - 0.70710677).abs() < 1e-6 && n[2] == 0.0);
        assert!(voxel_down_sample(&pts, None, 0.0).is_err());
        assert!(voxel_down_sample(&[[0.0; 3], [1e6, 0.0, 0.0]], None, 1e-3).is_err());
        assert!(voxel_down_sample(&[], None, 1.0).unwrap().points.is_empty());
    }
}
