//! Point-set comparison: accuracy, completeness, Chamfer-L1, normal consistency,
//! precision, recall and F-score, overall and on the objects alone, and the
//! [`Metrics`] record every protocol returns.
//!
//! Definitions (GO-Surf's `compute_metrics`, MonoSDF's `evaluate`, NICE-SLAM's
//! `calc_3d_metric` agree on them, and differ only in the details [`CompareSpec`] holds):
//! * accuracy: mean distance from each predicted point to its nearest ground-truth point;
//! * completeness: mean distance from each ground-truth point to its nearest predicted point;
//! * chamfer: the mean of the two (C-L1);
//! * normal consistency: mean |n_pred · n_gt| over nearest-neighbour pairs, averaged over
//!   both directions (the absolute value forgives inconsistently oriented meshes, as
//!   GO-Surf does);
//! * precision / recall: the fraction of predicted / ground-truth points whose distance is
//!   within the threshold (`≤` for GO-Surf, `<` for MonoSDF and NICE-SLAM);
//! * F-score: 2PR / (P + R), 0 when both are 0.
//!
//! On the objects alone (ground truth with face labels): the predicted points whose
//! nearest ground-truth point lies on an OBJECT face, and the ground-truth points on
//! OBJECT faces; their distances are those to the whole other set, so an object is not
//! credited for points that belong to the wall behind it, nor blamed for them. With no
//! predicted point next to an object, the objects' precision is 0 (the prediction put
//! nothing there).

use crate::kdtree::{KdTree, Neighbor};
use geom::label;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Points with unit normals and, for the ground truth, optional per-point part labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointSet {
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// Part label of each point ([`geom::label`]), when the mesh has face labels.
    pub labels: Option<Vec<u8>>,
}

/// The details in which protocols differ, in the meshes' units.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareSpec {
    /// Distance threshold of precision and recall.
    pub threshold: f64,
    /// Whether a distance equal to a threshold counts (`≤`) or not (`<`).
    pub inclusive: bool,
    /// A second, finer threshold (2 cm for rooms in metres), when reported.
    pub fine_threshold: Option<f64>,
    /// Distances at or above this are left out of the means (DTU's outlier rule).
    pub cap: Option<f64>,
    /// Factor from the meshes' units to the reported unit (100 for metres → cm).
    pub report_scale: f64,
    /// Name of the reported unit.
    pub unit: String,
}

/// The JSON keys every evaluation reports (the objects-alone ones and `fscore_2cm` are null
/// where they do not apply); consumers and tests rely on them.
pub const REQUIRED_KEYS: [&str; 16] = [
    "accuracy",
    "completeness",
    "chamfer",
    "normal_consistency",
    "precision",
    "recall",
    "fscore",
    "threshold",
    "unit",
    "protocol",
    "points_pred",
    "points_gt",
    "objects_fscore",
    "objects_precision",
    "objects_recall",
    "fscore_2cm",
];

/// [`Metrics::structure_rms`] and [`Metrics::structure_offset`] of one part of a room's
/// structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StructurePart {
    /// `walls`, `floor` or `ceiling`.
    pub part: String,
    pub rms: f64,
    pub offset: f64,
    /// Predicted points compared.
    pub points: usize,
    /// Share of this part's ground-truth points farther than the threshold from the
    /// prediction: holes in it.
    #[serde(default)]
    pub holes: f64,
}

/// The result of an evaluation. Distances are in [`Metrics::unit`]; precision, recall and
/// F-scores are fractions in [0, 1] (the table printed by `Display` shows them in %).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The protocol's name (`neural-rgbd`, `replica`, `scannet`, `dtu-like`).
    pub protocol: String,
    /// Unit of every distance here.
    pub unit: String,
    /// Threshold of precision, recall and F-score.
    pub threshold: f64,
    /// Mean distance prediction → ground truth.
    pub accuracy: f64,
    /// Mean distance ground truth → prediction.
    pub completeness: f64,
    /// Mean of accuracy and completeness (C-L1).
    pub chamfer: f64,
    /// Mean |n·n| of nearest neighbours, averaged over both directions.
    pub normal_consistency: f64,
    pub precision: f64,
    pub recall: f64,
    pub fscore: f64,
    /// The finer threshold (2 cm for rooms), when the protocol's units are metric.
    pub threshold_2cm: Option<f64>,
    pub precision_2cm: Option<f64>,
    pub recall_2cm: Option<f64>,
    pub fscore_2cm: Option<f64>,
    /// Metrics on furniture and objects alone (ground truth with face labels only).
    pub objects_precision: Option<f64>,
    pub objects_recall: Option<f64>,
    pub objects_fscore: Option<f64>,
    pub objects_fscore_2cm: Option<f64>,
    pub objects_accuracy: Option<f64>,
    pub objects_completeness: Option<f64>,
    /// Root-mean-square distance of the predicted points lying on the room's structure
    /// (nearest ground-truth point on a wall, floor or ceiling, within twice the threshold)
    /// to it: how flat and well placed the walls are (labelled ground truth only). The
    /// ground truth is a point sample, so this includes its spacing (~0.3 cm at 1 point per
    /// cm²).
    #[serde(default)]
    pub structure_rms: Option<f64>,
    /// Mean signed offset of the same points along the ground truth's normal: positive
    /// when the reconstructed walls stand in front of the true ones (on the side the normal
    /// points to, the room's inside for a room), negative behind them. A bias rather than
    /// a spread: the part of `structure_rms` a uniform shift of the walls would remove.
    #[serde(default)]
    pub structure_offset: Option<f64>,
    /// The same two figures for each part of the structure on its own (walls, floor,
    /// ceiling; a part without predicted points near it is left out): a floor standing
    /// 3 cm proud hides in the mean of all the walls.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub structure_parts: Vec<StructurePart>,
    /// Share of the structure's ground-truth points (walls, floor, ceiling) farther than
    /// the threshold from the prediction: the holes in it (labelled ground truth only).
    #[serde(default)]
    pub structure_holes: Option<f64>,
    /// Number of points compared.
    pub points_pred: usize,
    pub points_gt: usize,
    /// Number of points in the objects-alone comparison.
    pub points_objects_pred: Option<usize>,
    pub points_objects_gt: Option<usize>,
    /// Faces of each mesh that entered the comparison (after subdivision and culling).
    pub faces_pred: usize,
    pub faces_gt: usize,
    /// What was culled, from which mesh, and how.
    pub culling: String,
    /// Whether the ground truth was culled by the cameras.
    pub gt_culled: bool,
    /// Distances at or above this were left out of the means (dtu-like), in `unit`.
    pub distance_cap: Option<f64>,
    /// Fraction of predicted / ground-truth points left out of the means by the cap.
    pub capped_pred: Option<f64>,
    pub capped_gt: Option<f64>,
    /// Seed of the surface sampling.
    pub seed: u64,
}

impl std::fmt::Display for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let u = self.unit.as_str();
        // (metric, value, unit) rows, laid out once their widths are known.
        let mut rows: Vec<(String, String, String)> = Vec::new();
        let dist = |rows: &mut Vec<(String, String, String)>, name: &str, v: f64| {
            rows.push((name.into(), fmt_num(v), u.into()))
        };
        let pct = |rows: &mut Vec<(String, String, String)>, name: String, v: f64| {
            rows.push((name, format!("{:.2}", 100.0 * v), "%".into()))
        };
        dist(&mut rows, "accuracy", self.accuracy);
        dist(&mut rows, "completeness", self.completeness);
        dist(&mut rows, "chamfer (C-L1)", self.chamfer);
        rows.push(("normal consistency".into(), format!("{:.4}", self.normal_consistency), "-".into()));
        let t = fmt_len(self.threshold, u);
        pct(&mut rows, format!("precision @ {t}"), self.precision);
        pct(&mut rows, format!("recall @ {t}"), self.recall);
        pct(&mut rows, format!("F-score @ {t}"), self.fscore);
        let t2 = self.threshold_2cm.map(|t| fmt_len(t, u));
        if let (Some(t2), Some(p), Some(r), Some(fs)) = (&t2, self.precision_2cm, self.recall_2cm, self.fscore_2cm) {
            pct(&mut rows, format!("precision @ {t2}"), p);
            pct(&mut rows, format!("recall @ {t2}"), r);
            pct(&mut rows, format!("F-score @ {t2}"), fs);
        }
        if let (Some(p), Some(r), Some(fs)) = (self.objects_precision, self.objects_recall, self.objects_fscore) {
            pct(&mut rows, format!("objects precision @ {t}"), p);
            pct(&mut rows, format!("objects recall @ {t}"), r);
            pct(&mut rows, format!("objects F-score @ {t}"), fs);
            if let (Some(t2), Some(fs2)) = (&t2, self.objects_fscore_2cm) {
                pct(&mut rows, format!("objects F-score @ {t2}"), fs2);
            }
            if let Some(a) = self.objects_accuracy {
                dist(&mut rows, "objects accuracy", a);
            }
            if let Some(c) = self.objects_completeness {
                dist(&mut rows, "objects completeness", c);
            }
            if let Some(r) = self.structure_rms {
                dist(&mut rows, "walls/floor/ceiling RMS", r);
            }
            if let Some(o) = self.structure_offset {
                dist(&mut rows, "walls/floor/ceiling offset", o);
            }
            if let Some(h) = self.structure_holes {
                pct(&mut rows, format!("walls/floor/ceiling holes (> {t})"), h);
            }
            for part in &self.structure_parts {
                dist(&mut rows, &format!("{} RMS", part.part), part.rms);
                dist(&mut rows, &format!("{} offset", part.part), part.offset);
                pct(&mut rows, format!("{} holes", part.part), part.holes);
            }
        }
        if let Some(cap) = self.distance_cap {
            dist(&mut rows, "distance cap", cap);
        }
        let w = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(6).max(6);
        let wv = rows.iter().map(|r| r.1.len()).max().unwrap_or(5).max(5);
        writeln!(f, "protocol {}  (threshold {}, seed {})", self.protocol, t, self.seed)?;
        writeln!(f, "culling: {}", self.culling)?;
        writeln!(f, "{:<w$}  {:>wv$}  unit", "metric", "value")?;
        for (name, value, unit) in &rows {
            writeln!(f, "{name:<w$}  {value:>wv$}  {unit}")?;
        }
        if let (Some(a), Some(b)) = (self.capped_pred, self.capped_gt) {
            writeln!(
                f,
                "left out of the means by the cap: {:.2} % of predicted, {:.2} % of ground-truth points",
                100.0 * a,
                100.0 * b
            )?;
        }
        write!(
            f,
            "points: {} predicted, {} ground truth; faces: {} predicted, {} ground truth",
            self.points_pred, self.points_gt, self.faces_pred, self.faces_gt
        )?;
        if let (Some(a), Some(b)) = (self.points_objects_pred, self.points_objects_gt) {
            write!(f, "; object points: {a} predicted, {b} ground truth")?;
        }
        Ok(())
    }
}

/// Four significant digits.
fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 9) as usize;
    format!("{v:.digits$}")
}

/// Four significant digits without trailing zeros, and the unit: for labels.
fn fmt_len(v: f64, unit: &str) -> String {
    let s = fmt_num(v);
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
    format!("{s} {unit}")
}

fn within(d: f32, t: f64, inclusive: bool) -> bool {
    let d = d as f64;
    if inclusive {
        d <= t
    } else {
        d < t
    }
}

fn fraction(n: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        n as f64 / of as f64
    }
}

fn fscore(p: f64, r: f64) -> f64 {
    if p + r > 0.0 {
        2.0 * p * r / (p + r)
    } else {
        0.0
    }
}

/// Mean of the distances below `cap` (all of them without a cap), and the fraction left
/// out. With every distance at or above the cap the mean is reported as the cap itself.
fn capped_mean(nn: &[Neighbor], select: impl Fn(usize) -> bool + Sync, cap: Option<f64>) -> (f64, usize, usize) {
    let (sum, n, total) = nn
        .par_iter()
        .enumerate()
        .filter(|(i, _)| select(*i))
        .map(|(_, x)| {
            let d = x.distance as f64;
            if cap.is_some_and(|c| d >= c) {
                (0.0, 0usize, 1usize)
            } else {
                (d, 1, 1)
            }
        })
        .reduce(|| (0.0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
    let mean = if n > 0 { sum / n as f64 } else { cap.unwrap_or(0.0) };
    (mean, n, total)
}

fn count_within(nn: &[Neighbor], select: impl Fn(usize) -> bool + Sync, t: f64, inclusive: bool) -> usize {
    nn.par_iter().enumerate().filter(|(i, x)| select(*i) && within(x.distance, t, inclusive)).count()
}

fn dot_abs(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (a[0] as f64 * b[0] as f64 + a[1] as f64 * b[1] as f64 + a[2] as f64 * b[2] as f64).abs()
}

/// Compares two non-empty point sets, each with one normal per point. The protocol fills
/// in the fields about itself (name, culling, faces, seed).
pub(crate) fn compare(pred: &PointSet, gt: &PointSet, spec: &CompareSpec) -> Metrics {
    let gt_tree = KdTree::build(&gt.points);
    let pred_tree = KdTree::build(&pred.points);
    let acc_nn = gt_tree.nearest_many(&pred.points);
    let comp_nn = pred_tree.nearest_many(&gt.points);
    drop((gt_tree, pred_tree));

    let all = |_: usize| true;
    let (accuracy, acc_kept, _) = capped_mean(&acc_nn, all, spec.cap);
    let (completeness, comp_kept, _) = capped_mean(&comp_nn, all, spec.cap);
    // A query without a neighbour (an empty tree: no finite point on the other side) adds
    // nothing rather than indexing out of bounds.
    let nc = |nn: &[Neighbor], from: &PointSet, to: &PointSet| -> f64 {
        nn.par_iter()
            .enumerate()
            .filter_map(|(i, n)| Some(dot_abs(from.normals.get(i)?, to.normals.get(n.index as usize)?)))
            .sum()
    };
    let (nc_acc, nc_comp) = (nc(&acc_nn, pred, gt), nc(&comp_nn, gt, pred));
    let normal_consistency = 0.5 * nc_acc / acc_nn.len().max(1) as f64 + 0.5 * nc_comp / comp_nn.len().max(1) as f64;

    let pr = |t: f64,
              sel_pred: &(dyn Fn(usize) -> bool + Sync),
              sel_gt: &(dyn Fn(usize) -> bool + Sync),
              np: usize,
              ng: usize| {
        let p = fraction(count_within(&acc_nn, sel_pred, t, spec.inclusive), np);
        let r = fraction(count_within(&comp_nn, sel_gt, t, spec.inclusive), ng);
        (p, r, fscore(p, r))
    };
    let (precision, recall, f) = pr(spec.threshold, &all, &all, pred.points.len(), gt.points.len());
    let fine = spec.fine_threshold.map(|t| pr(t, &all, &all, pred.points.len(), gt.points.len()));

    let s = spec.report_scale;
    let mut m = Metrics {
        protocol: String::new(),
        unit: spec.unit.clone(),
        threshold: spec.threshold * s,
        accuracy: accuracy * s,
        completeness: completeness * s,
        chamfer: 0.5 * (accuracy + completeness) * s,
        normal_consistency,
        precision,
        recall,
        fscore: f,
        threshold_2cm: spec.fine_threshold.map(|t| t * s),
        precision_2cm: fine.map(|x| x.0),
        recall_2cm: fine.map(|x| x.1),
        fscore_2cm: fine.map(|x| x.2),
        objects_precision: None,
        objects_recall: None,
        objects_fscore: None,
        objects_fscore_2cm: None,
        objects_accuracy: None,
        objects_completeness: None,
        structure_rms: None,
        structure_offset: None,
        structure_parts: Vec::new(),
        structure_holes: None,
        points_pred: pred.points.len(),
        points_gt: gt.points.len(),
        points_objects_pred: None,
        points_objects_gt: None,
        faces_pred: 0,
        faces_gt: 0,
        culling: String::new(),
        gt_culled: false,
        distance_cap: spec.cap.map(|c| c * s),
        capped_pred: spec.cap.map(|_| 1.0 - fraction(acc_kept, acc_nn.len())),
        capped_gt: spec.cap.map(|_| 1.0 - fraction(comp_kept, comp_nn.len())),
        seed: 0,
    };

    if let Some(labels) = &gt.labels {
        structure_figures(&mut m, pred, gt, labels, (&acc_nn, &comp_nn), spec);
        let gt_obj = |i: usize| labels[i] == label::OBJECT;
        let n_gt_obj = (0..labels.len()).into_par_iter().filter(|&i| gt_obj(i)).count();
        if n_gt_obj > 0 {
            let pred_obj = |i: usize| labels.get(acc_nn[i].index as usize) == Some(&label::OBJECT);
            let n_pred_obj = (0..acc_nn.len()).into_par_iter().filter(|&i| pred_obj(i)).count();
            let (p, r, f) = pr(spec.threshold, &pred_obj, &gt_obj, n_pred_obj, n_gt_obj);
            m.objects_precision = Some(p);
            m.objects_recall = Some(r);
            m.objects_fscore = Some(f);
            m.objects_fscore_2cm = spec.fine_threshold.map(|t| pr(t, &pred_obj, &gt_obj, n_pred_obj, n_gt_obj).2);
            m.objects_accuracy = (n_pred_obj > 0).then(|| capped_mean(&acc_nn, pred_obj, spec.cap).0 * s);
            m.objects_completeness = Some(capped_mean(&comp_nn, gt_obj, spec.cap).0 * s);
            m.points_objects_pred = Some(n_pred_obj);
            m.points_objects_gt = Some(n_gt_obj);
        }
    }
    m
}

/// The walls', floor's and ceiling's figures: RMS and mean signed offset of the predicted
/// points near them (within twice the threshold), and the share of their ground truth
/// farther than the threshold from the prediction (holes), per part and together.
fn structure_figures(
    m: &mut Metrics,
    pred: &PointSet,
    gt: &PointSet,
    labels: &[u8],
    (acc_nn, comp_nn): (&[Neighbor], &[Neighbor]),
    spec: &CompareSpec,
) {
    let s = spec.report_scale;
    let near = 2.0 * spec.threshold;
    // Per label (wall, floor, ceiling): sum of squared distances, of signed offsets, count.
    let per_label = acc_nn
        .par_iter()
        .enumerate()
        .filter_map(|(i, x)| {
            let j = x.index as usize;
            let l = *labels.get(j).filter(|&&l| label::is_structure(l))?;
            if !(x.distance as f64 <= near) {
                return None;
            }
            let (p, q, n) = (pred.points.get(i)?, gt.points.get(j)?, gt.normals.get(j)?);
            let along: f64 = (0..3).map(|a| (p[a] as f64 - q[a] as f64) * n[a] as f64).sum();
            let mut acc = [(0.0f64, 0.0f64, 0usize); label::OBJECT as usize];
            acc[l as usize] = ((x.distance as f64).powi(2), along, 1);
            Some(acc)
        })
        .reduce(
            || [(0.0, 0.0, 0); label::OBJECT as usize],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x = (x.0 + y.0, x.1 + y.1, x.2 + y.2);
                }
                a
            },
        );
    let (ss, so, n_s) = per_label.iter().fold((0.0, 0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
    m.structure_rms = (n_s > 0).then(|| (ss / n_s as f64).sqrt() * s);
    m.structure_offset = (n_s > 0).then(|| so / n_s as f64 * s);
    // Per label: ground-truth points, and those farther than the threshold (holes).
    let gt_far = (0..comp_nn.len())
        .into_par_iter()
        .filter_map(|j| {
            let l = *labels.get(j).filter(|&&l| label::is_structure(l))?;
            let mut acc = [(0usize, 0usize); label::OBJECT as usize];
            acc[l as usize] = (1, !within(comp_nn[j].distance, spec.threshold, spec.inclusive) as usize);
            Some(acc)
        })
        .reduce(
            || [(0, 0); label::OBJECT as usize],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x = (x.0 + y.0, x.1 + y.1);
                }
                a
            },
        );
    let (n_gt_s, far_s) = gt_far.iter().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    m.structure_holes = (n_gt_s > 0).then(|| fraction(far_s, n_gt_s));
    m.structure_parts = per_label
        .iter()
        .zip(gt_far)
        .zip([label::WALL, label::FLOOR, label::CEILING])
        .filter(|((a, _), _)| a.2 > 0)
        .map(|((a, g), l)| StructurePart {
            part: label::name(l).to_string(),
            rms: (a.0 / a.2 as f64).sqrt() * s,
            offset: a.1 / a.2 as f64 * s,
            points: a.2,
            holes: fraction(g.1, g.0),
        })
        .collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(points: Vec<[f32; 3]>, labels: Option<Vec<u8>>) -> PointSet {
        let normals = vec![[0.0, 0.0, 1.0]; points.len()];
        PointSet { points, normals, labels }
    }

    fn spec(inclusive: bool) -> CompareSpec {
        CompareSpec {
            threshold: 0.05,
            inclusive,
            fine_threshold: Some(0.02),
            cap: None,
            report_scale: 1.0,
            unit: "m".into(),
        }
    }

    #[test]
    fn hand_computed_case() {
        // Prediction: points 0, 3 and 10 cm above the ground truth's two points.
        let gt = set(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], None);
        let pred = set(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.03], [1.0, 0.0, 0.1]], None);
        let m = compare(&pred, &gt, &spec(false));
        assert!((m.accuracy - (0.0 + 0.03 + 0.1) / 3.0).abs() < 1e-6);
        assert!((m.completeness - 0.015).abs() < 1e-6);
        assert!((m.chamfer - 0.5 * (m.accuracy + m.completeness)).abs() < 1e-12);
        assert!((m.precision - 2.0 / 3.0).abs() < 1e-12 && m.recall == 1.0);
        assert!((m.fscore - 0.8).abs() < 1e-12);
        // At 2 cm: precision 1/3, recall 1/2 (the 3 cm point is too far).
        assert!((m.fscore_2cm.unwrap() - 0.4).abs() < 1e-12);
        assert!((m.normal_consistency - 1.0).abs() < 1e-12);
        assert!(m.objects_fscore.is_none());
    }

    /// Coordinates about 1e20 overflow every squared distance in f32; points that are not
    /// finite are left out of the k-d trees. Neither is a panic (it was an index out of
    /// bounds): the figures are what they can be, infinite distances and no matches.
    #[test]
    fn far_and_non_finite_points_do_not_panic() {
        let labels = Some(vec![label::WALL, label::OBJECT]);
        let gt = set(vec![[1e20, 0.0, 0.0], [0.0, 1e20, 0.0]], labels);
        let pred = set(vec![[-1e20, 0.0, 0.0], [0.0, 0.0, -1e20]], None);
        let m = compare(&pred, &gt, &spec(false));
        assert_eq!((m.precision, m.recall), (0.0, 0.0));
        assert!(m.accuracy.is_infinite(), "{}", m.accuracy);
        let gt = set(vec![[f32::NAN, 0.0, 0.0]], Some(vec![label::OBJECT]));
        let pred = set(vec![[0.0, 0.0, 0.0]], None);
        let m = compare(&pred, &gt, &spec(false));
        assert_eq!(m.precision, 0.0);
    }

    #[test]
    fn threshold_strictness_and_cap() {
        // A distance of exactly the threshold (1/16 is exact in f32 and f64).
        let gt = set(vec![[0.0, 0.0, 0.0]], None);
        let pred = set(vec![[0.0, 0.0, 0.0625]], None);
        let at = |inclusive| CompareSpec { threshold: 0.0625, ..spec(inclusive) };
        assert_eq!(compare(&pred, &gt, &at(true)).precision, 1.0);
        assert_eq!(compare(&pred, &gt, &at(false)).precision, 0.0);
        let pred = set(vec![[0.0, 0.0, 0.01], [0.0, 0.0, 1.0]], None);
        let capped = CompareSpec { cap: Some(0.5), report_scale: 100.0, unit: "cm".into(), ..spec(false) };
        let m = compare(&pred, &gt, &capped);
        assert!((m.accuracy - 1.0).abs() < 1e-5, "the 1 m outlier is left out: {}", m.accuracy);
        assert_eq!(m.capped_pred, Some(0.5));
        assert!((m.threshold - 5.0).abs() < 1e-12);
    }

    #[test]
    fn objects_alone() {
        // Ground truth: a wall point (label 0) and an object point (label 3) 1 m apart.
        // The prediction has the wall exactly and a point 3 cm off the object.
        let gt = set(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], Some(vec![label::WALL, label::OBJECT]));
        let pred = set(vec![[0.0, 0.0, 0.0], [1.03, 0.0, 0.0]], None);
        let m = compare(&pred, &gt, &spec(false));
        assert_eq!(m.points_objects_pred, Some(1));
        assert_eq!(m.points_objects_gt, Some(1));
        assert_eq!(m.objects_fscore, Some(1.0));
        assert_eq!(m.objects_fscore_2cm, Some(0.0));
        assert!((m.objects_accuracy.unwrap() - 0.03).abs() < 1e-6);
        // Only the wall point counts for the structure RMS (exact here).
        assert!(m.structure_rms.unwrap() < 1e-6);
    }

    #[test]
    fn structure_rms_of_an_offset_wall() {
        // A wall sampled on a 1 cm grid; the prediction 1 cm and 3 cm in front of it, and a
        // stray point 50 cm away that is not on the wall (left out).
        let mut gt_pts = Vec::new();
        for i in 0..50 {
            for j in 0..50 {
                gt_pts.push([i as f32 * 0.01, j as f32 * 0.01, 0.0]);
            }
        }
        let n = gt_pts.len();
        let gt = set(gt_pts, Some(vec![label::WALL; n]));
        let pred = set(vec![[0.2, 0.2, 0.01], [0.3, 0.3, 0.03], [0.2, 0.2, 0.5]], None);
        let m = compare(&pred, &gt, &spec(false));
        let want = ((0.01f64.powi(2) + 0.03f64.powi(2)) / 2.0).sqrt();
        assert!((m.structure_rms.unwrap() - want).abs() < 1e-6, "{:?} vs {want}", m.structure_rms);
        // Both in front of it (the normal's side): the offset is their mean, +2 cm.
        assert!((m.structure_offset.unwrap() - 0.02).abs() < 1e-6, "{:?}", m.structure_offset);
        // One of them behind it instead: the signs cancel, the RMS does not change.
        let pred = set(vec![[0.2, 0.2, -0.01], [0.3, 0.3, 0.01], [0.2, 0.2, 0.5]], None);
        let m = compare(&pred, &gt, &spec(false));
        assert!(m.structure_offset.unwrap().abs() < 1e-6, "{:?}", m.structure_offset);
        assert!((m.structure_rms.unwrap() - 0.01).abs() < 1e-6, "{:?}", m.structure_rms);
    }

    /// Holes: the share of a part's ground truth that no predicted point comes within the
    /// threshold of, per part and over the whole structure.
    #[test]
    fn holes_are_the_ground_truth_left_uncovered() {
        // A wall (x = 0) and a floor (z = 0), 20 × 20 points each on a 1 cm grid; the
        // prediction covers the wall's lower half (rows 0–9) and the whole floor.
        let (mut pts, mut labels) = (Vec::new(), Vec::new());
        for i in 0..20 {
            for j in 0..20 {
                let (u, v) = (i as f32 * 0.01, j as f32 * 0.01);
                pts.push([0.0, u, 0.5 + v]);
                labels.push(label::WALL);
                pts.push([0.5 + u, v, 0.0]);
                labels.push(label::FLOOR);
            }
        }
        let gt = set(pts.clone(), Some(labels));
        let pred: Vec<[f32; 3]> = pts.iter().copied().filter(|p| p[0] != 0.0 || p[2] < 0.5 + 0.095).collect();
        // Threshold 5 mm: a wall point 1 cm above the covered half is already a hole.
        let m = compare(&set(pred, None), &gt, &CompareSpec { threshold: 0.005, ..spec(false) });
        let parts: Vec<(&str, f64)> = m.structure_parts.iter().map(|p| (p.part.as_str(), p.holes)).collect();
        assert_eq!(parts, [("walls", 0.5), ("floor", 0.0)]);
        assert!((m.structure_holes.unwrap() - 0.25).abs() < 1e-12, "{:?}", m.structure_holes);
    }

    #[test]
    fn structure_parts_separate_a_proud_floor_from_flat_walls() {
        // A wall (x = 0, normal +x) and a floor (z = 0, normal +z), each a 1 cm grid; the
        // prediction lies on the wall and 3 cm above the floor.
        let (mut pts, mut labels, mut normals) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..40 {
            for j in 0..40 {
                let (u, v) = (0.2 + i as f32 * 0.01, 0.2 + j as f32 * 0.01);
                pts.push([0.0, u, v]);
                normals.push([1.0, 0.0, 0.0]);
                labels.push(label::WALL);
                pts.push([u, v, 0.0]);
                normals.push([0.0, 0.0, 1.0]);
                labels.push(label::FLOOR);
            }
        }
        let mut gt = set(pts, Some(labels));
        gt.normals = normals;
        let pred = set(vec![[0.0, 0.3, 0.3], [0.0, 0.4, 0.4], [0.3, 0.3, 0.03], [0.4, 0.4, 0.03]], None);
        let m = compare(&pred, &gt, &spec(false));
        let names: Vec<&str> = m.structure_parts.iter().map(|p| p.part.as_str()).collect();
        assert_eq!(names, ["walls", "floor"], "no ceiling points: no ceiling row");
        let (walls, floor) = (&m.structure_parts[0], &m.structure_parts[1]);
        assert_eq!((walls.points, floor.points), (2, 2));
        assert!(walls.rms < 1e-6 && walls.offset.abs() < 1e-6, "{walls:?}");
        assert!((floor.rms - 0.03).abs() < 1e-6 && (floor.offset - 0.03).abs() < 1e-6, "{floor:?}");
        // The overall figures are the pooled ones.
        assert!((m.structure_offset.unwrap() - 0.015).abs() < 1e-6, "{:?}", m.structure_offset);
    }
}
