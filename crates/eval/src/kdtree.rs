//! A k-d tree for nearest-neighbour queries between large point sets.
//!
//! Built by recursive median splits (`select_nth_unstable`, O(n) per level, so O(n log n)
//! in all; subtrees above a size are built on separate threads) along the longest side of
//! each node's tight bounding box, which keeps nodes compact on the planar, axis-aligned
//! surfaces rooms are made of. The tree is implicit: a node holding entries `[lo, hi)`
//! keeps its median point at `mid = lo + (hi − lo)/2`, its children hold `[lo, mid)` and
//! `[mid + 1, hi)`, and the split axis is stored at position `mid`, so the whole tree is
//! the reordered points plus one byte per point. Points are `f32`: 16 bytes
//! per entry with the original index, four to a cache line.
//!
//! Batch queries run in parallel with rayon, in Morton order of the query points, so
//! consecutive queries walk the same branches and stay in cache.
//!
//! ```
//! use eval::kdtree::KdTree;
//! let tree = KdTree::build(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]);
//! let n = tree.nearest([0.9, 0.1, 0.0]).unwrap();
//! assert_eq!(n.index, 1);
//! assert!((n.distance - 0.02f32.sqrt()).abs() < 1e-6);
//! ```

use rayon::prelude::*;

/// Largest number of points in a leaf: small enough that leaf scans are cheap, large
/// enough that the tree's overhead stays small.
const LEAF: usize = 8;
/// Subtrees larger than this are built on separate threads.
const PARALLEL_BUILD: usize = 1 << 15;
/// Queries per parallel task.
const QUERY_CHUNK: usize = 2048;

#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(16))]
struct Entry {
    p: [f32; 3],
    index: u32,
}

/// The nearest point found for a query: its index in the point set the tree was built
/// from and its Euclidean distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor {
    pub index: u32,
    pub distance: f32,
}

impl Neighbor {
    /// What a query against an empty tree returns.
    pub const NONE: Neighbor = Neighbor { index: u32::MAX, distance: f32::INFINITY };
}

/// A k-d tree over 3D points.
#[derive(Debug, Clone, Default)]
pub struct KdTree {
    entries: Vec<Entry>,
    axes: Vec<u8>,
}

impl KdTree {
    /// Builds the tree. Non-finite points are left out (they are nobody's nearest
    /// neighbour); indices still refer to positions in `points`.
    pub fn build(points: &[[f32; 3]]) -> Self {
        let mut entries: Vec<Entry> = points
            .par_iter()
            .enumerate()
            .filter(|(_, p)| p.iter().all(|c| c.is_finite()))
            .map(|(i, p)| Entry { p: *p, index: i as u32 })
            .collect();
        let mut axes = vec![0u8; entries.len()];
        build_node(&mut entries, &mut axes);
        KdTree { entries, axes }
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The nearest point to `q`, `None` for an empty tree. The answer is always a point of
    /// the tree, even where every squared distance overflows to infinity (points ~1e19
    /// apart) or the query is not finite: its distance is then infinite or NaN.
    pub fn nearest(&self, q: [f32; 3]) -> Option<Neighbor> {
        let first = self.entries.first()?;
        let mut best = (dist2(&first.p, &q), first.index);
        self.search(0, self.entries.len(), &q, &mut best);
        Some(Neighbor { index: best.1, distance: best.0.sqrt() })
    }

    /// Nearest points of many queries, in parallel, in the queries' order.
    /// Against an empty tree every answer is [`Neighbor::NONE`].
    pub fn nearest_many(&self, queries: &[[f32; 3]]) -> Vec<Neighbor> {
        if self.entries.is_empty() {
            return vec![Neighbor::NONE; queries.len()];
        }
        let order = morton_order(queries);
        let found: Vec<Neighbor> = order
            .par_chunks(QUERY_CHUNK)
            .flat_map_iter(|chunk| chunk.iter().map(|&i| self.nearest(queries[i as usize]).unwrap_or(Neighbor::NONE)))
            .collect();
        let mut out = vec![Neighbor::NONE; queries.len()];
        for (&i, n) in order.iter().zip(found) {
            out[i as usize] = n;
        }
        out
    }

    fn search(&self, lo: usize, hi: usize, q: &[f32; 3], best: &mut (f32, u32)) {
        if hi - lo <= LEAF {
            for e in &self.entries[lo..hi] {
                let d2 = dist2(&e.p, q);
                if d2 < best.0 {
                    *best = (d2, e.index);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let axis = self.axes[mid] as usize;
        let m = &self.entries[mid];
        let d2 = dist2(&m.p, q);
        if d2 < best.0 {
            *best = (d2, m.index);
        }
        let diff = q[axis] - m.p[axis];
        // Left entries have coordinates ≤ the median's, right ones ≥ it, so the far side
        // is at least |diff| away along the axis.
        if diff < 0.0 {
            self.search(lo, mid, q, best);
            if diff * diff < best.0 {
                self.search(mid + 1, hi, q, best);
            }
        } else {
            self.search(mid + 1, hi, q, best);
            if diff * diff < best.0 {
                self.search(lo, mid, q, best);
            }
        }
    }
}

fn dist2(p: &[f32; 3], q: &[f32; 3]) -> f32 {
    let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

fn build_node(entries: &mut [Entry], axes: &mut [u8]) {
    let n = entries.len();
    if n <= LEAF {
        return;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for e in entries.iter() {
        for k in 0..3 {
            lo[k] = lo[k].min(e.p[k]);
            hi[k] = hi[k].max(e.p[k]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = n / 2;
    entries.select_nth_unstable_by(mid, |a, b| a.p[axis].total_cmp(&b.p[axis]));
    axes[mid] = axis as u8;
    // The median stays at `mid`; the children are the entries on either side of it.
    let (el, rest) = entries.split_at_mut(mid);
    let (al, ar_rest) = axes.split_at_mut(mid);
    let (er, ar) = (&mut rest[1..], &mut ar_rest[1..]);
    if n > PARALLEL_BUILD {
        rayon::join(|| build_node(el, al), || build_node(er, ar));
    } else {
        build_node(el, al);
        build_node(er, ar);
    }
}

/// Indices of `points` sorted along a 30-bit Morton curve over their bounding box
/// (non-finite points go last).
fn morton_order(points: &[[f32; 3]]) -> Vec<u32> {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in points.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let scale: [f32; 3] = [0, 1, 2].map(|k| if hi[k] > lo[k] { 1023.0 / (hi[k] - lo[k]) } else { 0.0 });
    let mut keyed: Vec<(u32, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            if !p.iter().all(|c| c.is_finite()) {
                return (u32::MAX, i as u32);
            }
            let c = [0, 1, 2].map(|k| (((p[k] - lo[k]) * scale[k]) as u32).min(1023));
            (spread(c[0]) | (spread(c[1]) << 1) | (spread(c[2]) << 2), i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Spreads the low 10 bits of `x` to every third bit.
fn spread(x: u32) -> u32 {
    let mut x = x & 0x3FF;
    x = (x | (x << 16)) & 0x030000FF;
    x = (x | (x << 8)) & 0x0300F00F;
    x = (x | (x << 4)) & 0x030C30C3;
    x = (x | (x << 2)) & 0x09249249;
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use geom::rng::Rng;

    fn random_points(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut g = Rng::from_state(seed);
        (0..n).map(|_| [g.next_f64() as f32, g.next_f64() as f32, (g.next_f64() * 0.1) as f32]).collect()
    }

    fn brute(points: &[[f32; 3]], q: [f32; 3]) -> f32 {
        points
            .iter()
            .map(|p| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt())
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn matches_brute_force() {
        let pts = random_points(5000, 1);
        let queries = random_points(2000, 2);
        let tree = KdTree::build(&pts);
        let found = tree.nearest_many(&queries);
        for (q, n) in queries.iter().zip(&found) {
            let b = brute(&pts, *q);
            assert!((n.distance - b).abs() <= 1e-6, "{} vs {b}", n.distance);
            let p = pts[n.index as usize];
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            assert!((d - n.distance).abs() <= 1e-6);
        }
    }

    /// Points ~1e20 apart: every squared distance overflows f32 to infinity, and no
    /// candidate is "nearer" than the starting infinity. The answer is still a point of the
    /// tree (it used to be index u32::MAX, an out-of-bounds index for the caller).
    #[test]
    fn overflowing_distances_still_name_a_point() {
        let pts = vec![[1e20, 0.0, 0.0], [-1e20, 1e20, 0.0], [0.0, -1e20, 1e20]];
        let tree = KdTree::build(&pts);
        for q in [[0.0, 0.0, 0.0], [-1e20, -1e20, -1e20], [f32::NAN, 0.0, 0.0]] {
            let n = tree.nearest(q).unwrap();
            assert!((n.index as usize) < pts.len(), "{q:?}: {n:?}");
        }
        for n in tree.nearest_many(&[[3e20, 3e20, 3e20], [0.0, 0.0, 0.0]]) {
            assert!((n.index as usize) < pts.len(), "{n:?}");
        }
    }

    #[test]
    fn planar_duplicate_and_bad_points() {
        // Many points on one plane with duplicates: ties must not break the search.
        let mut pts: Vec<[f32; 3]> =
            (0..3000).map(|i| [(i % 50) as f32 * 0.01, (i / 50 % 30) as f32 * 0.01, 0.0]).collect();
        pts.push([f32::NAN, 0.0, 0.0]);
        let tree = KdTree::build(&pts);
        assert_eq!(tree.len(), 3000);
        for q in random_points(500, 3) {
            let n = tree.nearest(q).unwrap();
            assert!((n.distance - brute(&pts[..3000], q)).abs() <= 1e-6);
        }
        assert!(KdTree::build(&[]).nearest([0.0; 3]).is_none());
        assert_eq!(KdTree::build(&[]).nearest_many(&[[0.0; 3]]), vec![Neighbor::NONE]);
    }
}
