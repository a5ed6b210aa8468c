//! Depth consistency (paper §3.3, Eq. 7–8): within a small patch of neighbouring pixels on
//! a textureless, confidently flat part of the scene, the surface must describe one plane.
//!
//! Per ray i of a patch (n the surface normal at the patch centre's crossing, d_i the unit
//! ray direction, t*_i the ray's first SDF crossing), q_i = t*_i·|d_i·n| is the distance of
//! the ray's surface point from the plane through the camera centre orthogonal to n: the
//! same for every ray exactly when the points lie on one plane with normal n, whatever its
//! tilt. The loss of a patch is the mean of |q_i − median q|, the L1 distance of its points
//! from the plane with normal n that fits them best in L1: a bump is pulled back onto the
//! plane the rest of the patch describes, and the flat rays stay where they are. It is
//! differentiated through the crossings (∂t*/∂θ = −∂f/∂θ / f′), so only the zero level
//! moves. (Eq. 7 as printed, on the rendered depths Σ w t about the patch mean along the
//! rays, and the rendered-depth forms of this plane distance measured worse: they are not
//! zero on tilted planes, or pull the walls towards the cameras; docs/experiments.)
//!
//! Each patch counts only when both confidence signs are 1: the colour spread of the patch
//! in the image below t1 (sgn_c) and the variance of the prior's density around the
//! crossing on its tangent plane below t2 (sgn_σ).

use super::{PointGrads, PointTerm, SdfAt, MIN_SLOPE};
use serde::{Deserialize, Serialize};

/// The prior density's variance for sgn_σ is taken over this many points on a circle of
/// [`PROBE_RADIUS`] (normalised units) in the tangent plane.
pub const PROBES: usize = 8;
pub const PROBE_RADIUS: f32 = 0.02;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthConfig {
    pub enabled: bool,
    /// Fraction of the run from which it applies (paper: 0.75).
    pub from: f64,
    /// λ4 (paper: 0.5).
    pub weight: f32,
    /// Patches per step, their side in rays and the pixel stride between rays.
    pub patches: usize,
    pub size: u32,
    pub stride: u32,
    /// sgn_c: the patch's colour standard deviation (mean over R, G, B, in [0, 1]) must be
    /// below t1 (0.04 ≈ the 10/255 of the authors' draft).
    pub t1: f32,
    /// sgn_σ: the prior density's variance around the crossing in the tangent plane must be
    /// below t2.
    pub t2: f32,
}

impl Default for DepthConfig {
    fn default() -> Self {
        DepthConfig { enabled: false, from: 0.75, weight: 0.5, patches: 32, size: 3, stride: 4, t1: 0.04, t2: 0.1 }
    }
}

/// Loss of one patch and its gradient with respect to each crossing t*_i, given the
/// crossings and |cos⟨n, d_i⟩| (held constant: the normal is not differentiated). Eq. 7
/// sums ‖·‖₂ of a scalar per ray, i.e. absolute values: the loss is the mean over the patch
/// of |q_i − median q|. The median minimises Σ|q_i − m| over m, so its own movement changes
/// the loss by nothing: ∂/∂t_j = c_j/n · sgn e_j; rays within 1e-6 of the median (the
/// median ray itself, and rounding-level ties) count as on the plane.
pub fn patch_loss(depths: &[f32], cos: &[f32]) -> (f32, Vec<f32>) {
    let n = depths.len();
    if n < 2 {
        return (0.0, vec![0.0; n]);
    }
    let nf = n as f32;
    let q: Vec<f32> = depths.iter().zip(cos).map(|(d, c)| d * c).collect();
    let mut sorted = q.clone();
    sorted.sort_by(f32::total_cmp);
    let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
    let e: Vec<f32> = q.iter().map(|x| x - median).collect();
    let loss = e.iter().map(|x| x.abs()).sum::<f32>() / nf;
    let grad = e.iter().zip(cos).map(|(x, c)| if x.abs() <= 1e-6 { 0.0 } else { c / nf * x.signum() }).collect();
    (loss, grad)
}

/// sgn_c of a patch from its target colours (n × 3): the mean over channels of the
/// per-channel standard deviation, below `t1`.
pub fn flat_color(colors: &[f32], t1: f32) -> bool {
    let n = colors.len() / 3;
    if n == 0 {
        return false;
    }
    let mut sd = 0.0f32;
    for ch in 0..3 {
        let mean = (0..n).map(|i| colors[i * 3 + ch]).sum::<f32>() / n as f32;
        let var = (0..n).map(|i| (colors[i * 3 + ch] - mean).powi(2)).sum::<f32>() / n as f32;
        sd += var.sqrt();
    }
    sd / 3.0 < t1
}

/// The patches of a step that count, `size` rays each, one after the other:
/// the rays (normalised frame, n × 3 each), their first crossings at the step's start, and
/// |cos⟨n, d_i⟩| of each.
#[derive(Default)]
pub struct CrossingPatches {
    pub size: usize,
    pub origins: Vec<f32>,
    pub dirs: Vec<f32>,
    pub t: Vec<f32>,
    pub cos: Vec<f32>,
}

/// Depth consistency as a term on SDF values: the sum over `patches` of each
/// patch's loss at its refined crossings, over the `drawn` patches of the step (a patch
/// failing a sign counts zero, as in Eq. 7), differentiated through the crossings.
pub struct CrossingDepth<'a> {
    pub patches: &'a CrossingPatches,
    pub drawn: usize,
    pub weight: f32,
}

impl PointTerm for CrossingDepth<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        let (patches, drawn) = (self.patches, self.drawn);
        if patches.t.is_empty() || drawn == 0 {
            return PointGrads::none(sdf);
        }
        let (origins, dirs) = (&patches.origins, &patches.dirs);
        let mut t = patches.t.clone();
        let slope = sdf.refine_crossings(origins, dirs, &mut t);
        let lam = self.weight / drawn as f32;
        let (mut loss, mut pts, mut d_f) = (0.0f64, Vec::new(), Vec::new());
        for start in (0..t.len()).step_by(patches.size) {
            let rays = start..start + patches.size;
            if slope[rays.clone()].iter().any(|&s| s >= -MIN_SLOPE) {
                continue;
            }
            let (l, g) = patch_loss(&t[rays.clone()], &patches.cos[rays.clone()]);
            loss += l as f64;
            for (i, gi) in rays.zip(g) {
                if gi != 0.0 {
                    pts.extend((0..3).map(|a| origins[3 * i + a] + t[i] * dirs[3 * i + a]));
                    d_f.push(-lam * gi / slope[i]);
                }
            }
        }
        let (d_feat, g_mlp) = sdf.value_backward(&pts, |j| d_f[j]);
        let count = d_f.len();
        PointGrads { loss: (loss / drawn as f64) as f32, positions: pts, d_feat, g_mlp, count }
    }
}

impl crate::train::Trainer<'_> {
    /// Per depth-consistency patch (rays `k·n..(k+1)·n` of `pb`), |cos⟨n, d_i⟩| of each
    /// ray when the patch counts: its centre ray crosses the surface, the patch's colours
    /// are flat (sgn_c) and the prior's density around the crossing on the tangent plane
    /// varies little (sgn_σ; always 1 without a prior). The normal n is the SDF's
    /// central-difference gradient at the centre's crossing.
    pub(crate) fn depth_patches(&self, pb: &render::RayBatch) -> Vec<Option<Vec<f32>>> {
        let dc = &self.config.depth;
        let p2 = (dc.size * dc.size) as usize;
        let np = pb.len() / p2;
        let centre = p2 / 2;
        let (co, cd): (Vec<f32>, Vec<f32>) = (
            (0..np).flat_map(|k| pb.origin(k * p2 + centre)).collect(),
            (0..np).flat_map(|k| pb.direction(k * p2 + centre)).collect(),
        );
        let hits = self.crossings(&co, &cd);
        let mut pts = Vec::with_capacity(np * 3);
        for k in 0..np {
            let t = hits[k].unwrap_or(0.0);
            pts.extend((0..3).map(|a| co[3 * k + a] + t * cd[3 * k + a]));
        }
        let probes = crate::field::central_difference_probes(&pts, self.fd_step());
        let mut f = vec![0.0f32; probes.len() / 3];
        self.field.sdf(&probes, &mut f);
        let normals: Vec<f32> = (0..np)
            .flat_map(|k| {
                let g =
                    glam::Vec3::new(f[6 * k] - f[6 * k + 1], f[6 * k + 2] - f[6 * k + 3], f[6 * k + 4] - f[6 * k + 5]);
                g.normalize_or_zero().to_array()
            })
            .collect();
        let flat_density: Vec<bool> = match self.prior {
            Some(prior) => {
                prior.density_variance(&pts, &normals, PROBE_RADIUS, PROBES).iter().map(|v| *v < dc.t2).collect()
            }
            None => vec![true; np],
        };
        (0..np)
            .map(|k| {
                let n = glam::Vec3::from_slice(&normals[3 * k..3 * k + 3]);
                let rays = k * p2..(k + 1) * p2;
                let ok = hits[k].is_some()
                    && n != glam::Vec3::ZERO
                    && flat_density[k]
                    && flat_color(&pb.colors[rays.start * 3..rays.end * 3], dc.t1);
                ok.then(|| rays.map(|i| glam::Vec3::from_array(pb.direction(i)).dot(n).abs()).collect())
            })
            .collect()
    }

    /// The step's patches: for each patch of `pb` that counts (`cos` from
    /// [`Self::depth_patches`]), its rays and their first crossings; a patch with a ray
    /// that crosses nothing is left out.
    pub(crate) fn crossing_patches(&self, pb: &render::RayBatch, cos: &[Option<Vec<f32>>]) -> CrossingPatches {
        let p2 = (self.config.depth.size * self.config.depth.size) as usize;
        let active: Vec<(usize, &Vec<f32>)> =
            cos.iter().enumerate().filter_map(|(k, c)| Some((k, c.as_ref()?))).collect();
        let rays: Vec<usize> = active.iter().flat_map(|&(k, _)| k * p2..(k + 1) * p2).collect();
        let origins: Vec<f32> = rays.iter().flat_map(|&i| pb.origin(i)).collect();
        let dirs: Vec<f32> = rays.iter().flat_map(|&i| pb.direction(i)).collect();
        let hits = self.crossings(&origins, &dirs);
        let mut out = CrossingPatches { size: p2, ..Default::default() };
        for (j, &(_, c)) in active.iter().enumerate() {
            let Some(t) = hits[j * p2..(j + 1) * p2].iter().copied().collect::<Option<Vec<f32>>>() else { continue };
            out.origins.extend_from_slice(&origins[3 * j * p2..3 * (j + 1) * p2]);
            out.dirs.extend_from_slice(&dirs[3 * j * p2..3 * (j + 1) * p2]);
            out.t.extend(t);
            out.cos.extend_from_slice(c);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::gradcheck::{check, Tolerance};

    /// Depths along 3×3 rays from the origin to the plane n·x = h.
    fn plane_depths(n: [f32; 3], h: f32, bump: f32) -> (Vec<f32>, Vec<f32>) {
        let nn = glam::Vec3::from_array(n).normalize();
        let mut d = Vec::new();
        let mut c = Vec::new();
        for r in 0..3 {
            for k in 0..3 {
                let dir = glam::Vec3::new((k as f32 - 1.0) * 0.05, (r as f32 - 1.0) * 0.05, 1.0).normalize();
                let cos = dir.dot(nn).abs();
                let extra = if r == 1 && k == 1 { bump } else { 0.0 };
                d.push(h / cos + extra);
                c.push(cos);
            }
        }
        (d, c)
    }

    #[test]
    fn zero_on_any_plane_positive_on_a_bump() {
        for n in [[0.0, 0.0, 1.0], [0.3, -0.2, 1.0], [0.8, 0.1, 0.6]] {
            let (d, c) = plane_depths(n, 2.0, 0.0);
            let (l, _) = patch_loss(&d, &c);
            assert!(l < 1e-6, "plane {n:?}: {l}");
            // About the median only the bump is pulled.
            let (d, c) = plane_depths(n, 2.0, 0.05);
            let (l, g) = patch_loss(&d, &c);
            assert!(l > 1e-3, "bump on {n:?}");
            assert!(g[4] > 0.0 && g.iter().enumerate().all(|(i, v)| i == 4 || *v == 0.0), "{g:?}");
        }
    }

    #[test]
    fn gradients_match_central_differences() {
        let (mut d, c) = plane_depths([0.3, -0.2, 1.0], 2.0, 0.07);
        // Off the plane by a little each, so that no two rays tie (|e| has a kink at a tie).
        for (i, v) in d.iter_mut().enumerate() {
            *v += 2e-3 * (1.7 * i as f32).sin();
        }
        let eval = |_p: &[f32], x: &[f32]| vec![patch_loss(x, &c).0];
        let analytic =
            |_p: &[f32], x: &[f32], r: &[f32]| (vec![], patch_loss(x, &c).1.iter().map(|g| g * r[0]).collect());
        check("patch", &[], &d, eval, analytic, Tolerance::default()).unwrap();
    }

    #[test]
    fn colour_confidence() {
        let flat: Vec<f32> = (0..9).flat_map(|i| [0.5 + 0.002 * i as f32, 0.4, 0.3]).collect();
        assert!(flat_color(&flat, 0.04));
        let edge: Vec<f32> = (0..9).flat_map(|i| if i < 4 { [0.9, 0.9, 0.9] } else { [0.1, 0.1, 0.1] }).collect();
        assert!(!flat_color(&edge, 0.04));
    }
    /// The `crossing` form against finite differences: the patches' rays cross the initial
    /// sphere, their crossings are re-found at every evaluation, and the loss is the
    /// patches' L1 about their median plane distance.
    #[test]
    fn crossing_depth_backward_matches_finite_differences() {
        use crate::losses::testing::{check_point_term, eight_view_room, randomise_grid, trainer};
        let scene = eight_view_room();
        let mut t = trainer(&scene, |c| {
            c.depth.enabled = true;
            c.depth.weight = 0.7;
        });
        let mut rng = render::Rng::new(17);
        randomise_grid(&mut t, &mut rng);
        // 3 × 3 blocks of pixels whose rays all cross the (randomised) initial sphere.
        let mut patches = CrossingPatches { size: 9, ..Default::default() };
        let mut count = 0;
        let frames = t.sampler.train_frames().to_vec();
        'search: for f in frames {
            for (c0, r0) in (0..16u32).step_by(3).flat_map(|r| (0..22u32).step_by(3).map(move |c| (c, r))) {
                let pixels: Vec<[u32; 2]> = (0..3).flat_map(|r| (0..3).map(move |c| [c0 + c, r0 + r])).collect();
                let rays = t.sampler.rays_at(f, &pixels).unwrap();
                let hits: Option<Vec<f32>> = t.crossings(&rays.origins, &rays.directions).into_iter().collect();
                if let Some(hits) = hits {
                    patches.origins.extend_from_slice(&rays.origins);
                    patches.dirs.extend_from_slice(&rays.directions);
                    patches.t.extend(hits);
                    patches.cos.extend((0..9).map(|i| 0.6 + 0.04 * i as f32));
                    count += 1;
                    if count == 6 {
                        break 'search;
                    }
                }
            }
        }
        println!("{count} patches whose rays all cross");
        assert!(count >= 2);
        let term = CrossingDepth { patches: &patches, drawn: count, weight: 0.7 };
        let w = t.field.sdf_mlp.effective_weights();
        let loss = term.evaluate(&SdfAt { field: &t.field, w: &w, h: 0.01 }).loss;
        assert!(loss > 0.0, "the random grid bends the sphere: {loss}");
        check_point_term("depth crossings", &t, 0.01, |sdf| {
            let g = term.evaluate(sdf);
            (term.weight * g.loss, g)
        });
    }
}
