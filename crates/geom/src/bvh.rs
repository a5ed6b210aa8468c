//! A bounding volume hierarchy over a mesh's triangles, for closest-hit and any-hit
//! ray queries.
//!
//! The tree is built with a binned surface-area heuristic (16 bins per axis, all three
//! axes tried) and stored flattened in depth-first order, so the first child of a node is
//! the node right after it and only the second child's index is kept. Large subtrees are
//! built in parallel. Traversal is iterative with a small stack: closest-hit queries
//! box-test both children and walk the nearer first, any-hit (shadow, visibility)
//! queries stop at the first triangle hit.
//!
//! Boxes are stored and tested in `f32` (half the memory traffic of `f64`), padded outward
//! so rounding can only make them larger; triangles are intersected with Möller–Trumbore in
//! `f64` from the mesh's `f32` corners, so edges computed from them are exact and hits on
//! adjacent triangles agree with a brute-force loop to the last bits.
//!
//! ```
//! use geom::{Bvh, Ray, TriMesh};
//! use glam::DVec3;
//! let mesh = TriMesh {
//!     vertices: vec![[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]],
//!     faces: vec![[0, 1, 2]],
//!     ..Default::default()
//! };
//! let bvh = Bvh::build(&mesh);
//! let ray = Ray { origin: DVec3::new(0.2, 0.2, 0.0), direction: DVec3::Z, z_scale: 1.0 };
//! let hit = bvh.intersect(&ray, f64::INFINITY).unwrap();
//! assert!((hit.t - 1.0).abs() < 1e-12 && hit.face == 0);
//! ```

use crate::{Ray, TriMesh};
use rayon::prelude::*;

/// Closest hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit (distance along the unit direction).
    pub t: f64,
    /// Index of the face in the mesh the tree was built from.
    pub face: u32,
    /// Barycentric weight of the face's second corner.
    pub u: f64,
    /// Barycentric weight of the face's third corner.
    pub v: f64,
}

/// Hits closer than this to the ray origin are ignored, so a ray that starts on a surface
/// (a shadow ray offset by rounding only) does not hit the surface it leaves.
pub const T_MIN: f64 = 1e-9;

/// Bins per axis of the SAH build: 16 is within a few per cent of the full sweep.
const BINS: usize = 16;
/// Largest leaf the build makes when the SAH does not decide otherwise.
const MAX_LEAF: usize = 8;
/// Relative cost of a box test against a triangle test in the SAH.
const TRAVERSAL_COST: f32 = 1.0;
const TRIANGLE_COST: f32 = 1.5;
/// Subtrees with more triangles than this are built on separate threads.
const PARALLEL_THRESHOLD: usize = 16 * 1024;
/// Traversal stack depth: the build bounds the tree depth well below it.
const STACK: usize = 64;
/// Marks an inner node in `Node::count`; the low bits then hold the split axis.
const INNER: u32 = 1 << 31;

/// One node of the flattened tree (32 bytes, two to a cache line).
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct Node {
    min: [f32; 3],
    /// Leaf: first triangle in `tris`. Inner: index of the second child.
    offset: u32,
    max: [f32; 3],
    /// Leaf: number of triangles. Inner: `INNER | axis`.
    count: u32,
}

/// A triangle's box and centroid during the build.
#[derive(Debug, Clone, Copy)]
struct PrimRef {
    min: [f32; 3],
    max: [f32; 3],
    centroid: [f32; 3],
    face: u32,
}

#[derive(Debug, Clone, Copy)]
struct Bounds {
    min: [f32; 3],
    max: [f32; 3],
}

impl Bounds {
    const EMPTY: Bounds = Bounds { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] };

    fn grow_box(&mut self, min: &[f32; 3], max: &[f32; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(min[k]);
            self.max[k] = self.max[k].max(max[k]);
        }
    }

    fn grow_point(&mut self, p: &[f32; 3]) {
        self.grow_box(p, p);
    }

    fn half_area(&self) -> f32 {
        let d = [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]];
        if d[0] < 0.0 {
            return 0.0;
        }
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
}

/// A BVH over the triangles of a [`TriMesh`].
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Corners of each triangle in tree order (x0 y0 z0 x1 … z2).
    tris: Vec<[f32; 9]>,
    /// Mesh face index of each triangle in tree order.
    faces: Vec<u32>,
}

/// A ray prepared for box tests.
struct RayBoxes {
    origin: [f32; 3],
    inv: [f32; 3],
    /// Per axis, how far the slab distances may move because the origin was rounded to
    /// `f32` (|o − o_f32|·|1/d|, rounded up); subtracted from entries, added to exits.
    slack: [f32; 3],
    negative: [bool; 3],
}

impl RayBoxes {
    fn new(ray: &Ray) -> Self {
        let o = ray.origin.to_array();
        let d = ray.direction.to_array();
        let origin = o.map(|v| v as f32);
        let inv = d.map(|v| (1.0 / v) as f32);
        let slack = [0, 1, 2].map(|k| {
            let delta = (o[k] - origin[k] as f64).abs();
            if delta == 0.0 {
                0.0
            } else {
                (delta * (1.0 / d[k]).abs()) as f32 * (1.0 + 4.0 * f32::EPSILON)
            }
        });
        // The sign comes from the reciprocal, so −0 counts as negative (1/−0 = −∞) and the
        // slab bounds are swapped consistently with it.
        RayBoxes { origin, inv, slack, negative: inv.map(|v| v < 0.0) }
    }

    /// Entry distance into the node's box when the ray meets it within `(0, t_max)`.
    /// Comparisons are written so a NaN (0·∞ for a ray in a slab's plane) is ignored.
    #[inline(always)]
    fn enter(&self, n: &Node, t_max: f32) -> Option<f32> {
        let mut near = 0.0f32;
        let mut far = t_max;
        for k in 0..3 {
            let (lo, hi) = if self.negative[k] { (n.max[k], n.min[k]) } else { (n.min[k], n.max[k]) };
            let t0 = (lo - self.origin[k]) * self.inv[k] - self.slack[k];
            let t1 = (hi - self.origin[k]) * self.inv[k] + self.slack[k];
            if t0 > near {
                near = t0;
            }
            if t1 < far {
                far = t1;
            }
        }
        // The relative slack covers rounding of the slab distances (a few ulps each).
        (near <= far * (1.0 + 4.0 * f32::EPSILON)).then_some(near)
    }
}

/// Slack on the barycentric edge tests. Without it a ray through an edge shared by two
/// triangles can round to "outside" for both and slip through a closed mesh; with it such
/// a ray hits at least one of them (the closest-hit result is the same either way).
const EDGE_SLACK: f64 = 1e-9;

/// Möller–Trumbore in `f64`: `(t, u, v)` when the ray meets the triangle at `t` in
/// `(t_min, t_max)`.
#[inline(always)]
fn intersect_triangle(tri: &[f32; 9], ray: &Ray, t_min: f64, t_max: f64) -> Option<(f64, f64, f64)> {
    let p0 = [tri[0] as f64, tri[1] as f64, tri[2] as f64];
    let e1 = [tri[3] as f64 - p0[0], tri[4] as f64 - p0[1], tri[5] as f64 - p0[2]];
    let e2 = [tri[6] as f64 - p0[0], tri[7] as f64 - p0[1], tri[8] as f64 - p0[2]];
    let d = [ray.direction.x, ray.direction.y, ray.direction.z];
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = [ray.origin.x - p0[0], ray.origin.y - p0[1], ray.origin.z - p0[2]];
    let u = dot(s, p) * inv;
    if !(-EDGE_SLACK..=1.0 + EDGE_SLACK).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < -EDGE_SLACK || u + v > 1.0 + EDGE_SLACK {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > t_min && t < t_max).then_some((t, u.clamp(0.0, 1.0), v.clamp(0.0, 1.0)))
}

#[inline(always)]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline(always)]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Rounds a box outward by a relative margin, so the `f32` slab test (whose ray origin is
/// itself rounded to `f32`) can never miss a triangle that the `f64` test would hit.
fn pad(b: Bounds) -> ([f32; 3], [f32; 3]) {
    let mut min = b.min;
    let mut max = b.max;
    for k in 0..3 {
        let m = 1e-6 * (min[k].abs().max(max[k].abs()) + (max[k] - min[k])) + 1e-30;
        min[k] -= m;
        max[k] += m;
    }
    (min, max)
}

impl Bvh {
    /// Builds the tree. Faces that refer to missing vertices or have non-finite corners
    /// are left out (they can never be hit); degenerate faces are kept but never hit.
    pub fn build(mesh: &TriMesh) -> Self {
        let nv = mesh.vertices.len();
        let mut prims: Vec<PrimRef> = mesh
            .faces
            .par_iter()
            .enumerate()
            .filter_map(|(f, face)| {
                if face.iter().any(|&i| i as usize >= nv) {
                    return None;
                }
                let mut b = Bounds::EMPTY;
                for &i in face {
                    let v = &mesh.vertices[i as usize];
                    if v.iter().any(|c| !c.is_finite()) {
                        return None;
                    }
                    b.grow_point(v);
                }
                let centroid = [0.5 * (b.min[0] + b.max[0]), 0.5 * (b.min[1] + b.max[1]), 0.5 * (b.min[2] + b.max[2])];
                Some(PrimRef { min: b.min, max: b.max, centroid, face: f as u32 })
            })
            .collect();
        if prims.is_empty() {
            return Bvh { nodes: Vec::new(), tris: Vec::new(), faces: Vec::new() };
        }
        let nodes = build_subtree(&mut prims, 0, 0);
        let faces: Vec<u32> = prims.iter().map(|p| p.face).collect();
        let tris = faces
            .par_iter()
            .map(|&f| {
                let [a, b, c] = mesh.faces[f as usize];
                let (a, b, c) = (mesh.vertices[a as usize], mesh.vertices[b as usize], mesh.vertices[c as usize]);
                [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]]
            })
            .collect();
        Bvh { nodes, tris, faces }
    }

    /// Number of triangles in the tree.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Number of nodes (for statistics).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The closest hit with `t` in `(T_MIN, t_max)`.
    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        self.intersect_range(ray, T_MIN, t_max)
    }

    /// The closest hit with `t` in `(t_min, t_max)`.
    pub fn intersect_range(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        self.closest(ray, t_min, t_max)
    }

    /// True when anything lies on the ray with `t` in `(T_MIN, t_max)`: the shadow and
    /// visibility query, which stops at the first hit found.
    pub fn occluded(&self, ray: &Ray, t_max: f64) -> bool {
        self.any(ray, T_MIN, t_max).is_some()
    }

    /// Closest hits of many rays, in parallel.
    pub fn intersect_many(&self, rays: &[Ray], t_max: f64) -> Vec<Option<Hit>> {
        rays.par_iter().with_min_len(256).map(|r| self.intersect(r, t_max)).collect()
    }

    /// Occlusion of many rays, each up to its own `t_max`, in parallel.
    pub fn occluded_many(&self, rays: &[(Ray, f64)]) -> Vec<bool> {
        rays.par_iter().with_min_len(256).map(|(r, t)| self.occluded(r, *t)).collect()
    }

    /// Closest hit: both children are box-tested at their parent and the nearer is walked
    /// first, so far subtrees are skipped once a closer hit is known.
    fn closest(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        if self.nodes.is_empty() || t_max.is_nan() || t_max <= t_min {
            return None;
        }
        let rb = RayBoxes::new(ray);
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        // Box tests use the current best distance, rounded up so no closer hit is pruned.
        let box_limit =
            |t: f64| if t.is_finite() { (t as f32) * (1.0 + 4.0 * f32::EPSILON) + 1e-30 } else { f32::INFINITY };
        let mut limit = box_limit(t_best);
        rb.enter(&self.nodes[0], limit)?;
        // Both children are tested at their parent, so a node on the stack is known to be
        // entered at the stored distance and is skipped once a closer hit is found.
        let mut stack = [(0u32, 0f32); STACK];
        let mut sp = 0usize;
        let mut idx = 0u32;
        'walk: loop {
            let node = &self.nodes[idx as usize];
            if node.count & INNER == 0 {
                let first = node.offset as usize;
                for i in first..first + node.count as usize {
                    if let Some((t, u, v)) = intersect_triangle(&self.tris[i], ray, t_min, t_best) {
                        t_best = t;
                        limit = box_limit(t_best);
                        best = Some(Hit { t, face: self.faces[i], u, v });
                    }
                }
            } else {
                let (a, b) = (idx + 1, node.offset);
                let ta = rb.enter(&self.nodes[a as usize], limit);
                let tb = rb.enter(&self.nodes[b as usize], limit);
                match (ta, tb) {
                    (Some(ta), Some(tb)) => {
                        // Nearer child first; the other waits on the stack.
                        let (near, far, t_far) = if ta <= tb { (a, b, tb) } else { (b, a, ta) };
                        if sp == STACK {
                            // Unreachable with the depth the build produces; fall back to a
                            // full scan rather than a wrong answer.
                            return self.brute_force::<false>(ray, t_min, t_max);
                        }
                        stack[sp] = (far, t_far);
                        sp += 1;
                        idx = near;
                        continue;
                    }
                    (Some(_), None) => {
                        idx = a;
                        continue;
                    }
                    (None, Some(_)) => {
                        idx = b;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            while sp > 0 {
                sp -= 1;
                let (n, t_enter) = stack[sp];
                if t_enter <= limit {
                    idx = n;
                    continue 'walk;
                }
            }
            break;
        }
        best
    }

    /// Any hit: one box test per visited node and children ordered by the ray's sign along
    /// the split axis only. Measured on the room scene's shadow rays, this is ~10 % faster
    /// than the closest-hit walk, whose distance ordering buys nothing when any hit ends
    /// the query.
    fn any(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        if self.nodes.is_empty() || t_max.is_nan() || t_max <= t_min {
            return None;
        }
        let rb = RayBoxes::new(ray);
        let limit = if t_max.is_finite() { (t_max as f32) * (1.0 + 4.0 * f32::EPSILON) + 1e-30 } else { f32::INFINITY };
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut idx = 0u32;
        loop {
            let node = &self.nodes[idx as usize];
            if rb.enter(node, limit).is_some() {
                if node.count & INNER == 0 {
                    let first = node.offset as usize;
                    for i in first..first + node.count as usize {
                        if let Some((t, u, v)) = intersect_triangle(&self.tris[i], ray, t_min, t_max) {
                            return Some(Hit { t, face: self.faces[i], u, v });
                        }
                    }
                } else {
                    let axis = (node.count & 3) as usize;
                    let (first, second) = (idx + 1, node.offset);
                    // Visit the child on the ray's side of the split first.
                    let (near, far) = if rb.negative[axis] { (second, first) } else { (first, second) };
                    if sp < STACK {
                        stack[sp] = far;
                        sp += 1;
                        idx = near;
                        continue;
                    }
                    // Unreachable with the depth the build produces; fall back to a full
                    // scan rather than a wrong answer.
                    return self.brute_force::<true>(ray, t_min, t_max);
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            idx = stack[sp];
        }
        None
    }

    fn brute_force<const ANY: bool>(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        let mut best = None;
        let mut t_best = t_max;
        for (i, tri) in self.tris.iter().enumerate() {
            if let Some((t, u, v)) = intersect_triangle(tri, ray, t_min, t_best) {
                t_best = t;
                best = Some(Hit { t, face: self.faces[i], u, v });
                if ANY {
                    break;
                }
            }
        }
        best
    }
}

/// Builds the subtree over `prims` (which start at `first` in the final triangle order) and
/// returns its nodes in depth-first order; second-child offsets are relative to the
/// subtree's first node until the caller shifts them.
fn build_subtree(prims: &mut [PrimRef], first: usize, depth: usize) -> Vec<Node> {
    let mut nodes = Vec::with_capacity(2 * prims.len() / MAX_LEAF.max(1) + 1);
    if prims.len() <= PARALLEL_THRESHOLD {
        build_into(&mut nodes, prims, first, depth);
        return nodes;
    }
    let (bounds, centroids) = bounds_of(prims);
    let (min, max) = pad(bounds);
    match split(prims, &bounds, &centroids) {
        None => {
            build_into(&mut nodes, prims, first, depth);
            nodes
        }
        Some((axis, mid)) => {
            let (left, right) = prims.split_at_mut(mid);
            let (l, r) =
                rayon::join(|| build_subtree(left, first, depth + 1), || build_subtree(right, first + mid, depth + 1));
            let second = 1 + l.len() as u32;
            nodes.reserve(1 + l.len() + r.len());
            nodes.push(Node { min, offset: second, max, count: INNER | axis as u32 });
            nodes.extend(l.iter().map(|n| shifted(n, 1)));
            nodes.extend(r.iter().map(|n| shifted(n, second)));
            nodes
        }
    }
}

/// Shifts an inner node's second-child index by `by` (leaves point into the triangle
/// array, which does not move).
fn shifted(n: &Node, by: u32) -> Node {
    let mut n = *n;
    if n.count & INNER != 0 {
        n.offset += by;
    }
    n
}

/// Sequential build appending to `nodes`; second-child indices are relative to the
/// start of `nodes`' part made by the top-level caller (absolute once shifted).
fn build_into(nodes: &mut Vec<Node>, prims: &mut [PrimRef], first: usize, depth: usize) {
    let (bounds, centroids) = bounds_of(prims);
    let (min, max) = pad(bounds);
    let here = nodes.len();
    let n = prims.len() as u32;
    let as_leaf = |nodes: &mut Vec<Node>| nodes.push(Node { min, offset: first as u32, max, count: n });
    if prims.len() <= 2 || depth + 1 >= STACK - 4 {
        as_leaf(nodes);
        return;
    }
    match split(prims, &bounds, &centroids) {
        None => as_leaf(nodes),
        Some((axis, mid)) => {
            nodes.push(Node { min, offset: 0, max, count: INNER | axis as u32 });
            let (left, right) = prims.split_at_mut(mid);
            build_into(nodes, left, first, depth + 1);
            nodes[here].offset = nodes.len() as u32;
            build_into(nodes, right, first + mid, depth + 1);
        }
    }
}

fn bounds_of(prims: &[PrimRef]) -> (Bounds, Bounds) {
    let mut b = Bounds::EMPTY;
    let mut c = Bounds::EMPTY;
    for p in prims {
        b.grow_box(&p.min, &p.max);
        c.grow_point(&p.centroid);
    }
    (b, c)
}

/// Chooses a split by binned SAH and partitions `prims` in place. Returns the axis and the
/// number of primitives on the first side, or `None` when a leaf is cheaper (or all
/// centroids coincide and the leaf is small enough).
fn split(prims: &mut [PrimRef], bounds: &Bounds, centroids: &Bounds) -> Option<(usize, usize)> {
    let n = prims.len();
    let mut best: Option<(f32, usize, usize)> = None; // (cost, axis, bin boundary)
    for axis in 0..3 {
        let lo = centroids.min[axis];
        let extent = centroids.max[axis] - lo;
        if extent.is_nan() || extent <= 0.0 {
            continue;
        }
        let scale = BINS as f32 / extent;
        let mut counts = [0usize; BINS];
        let mut boxes = [Bounds::EMPTY; BINS];
        for p in prims.iter() {
            let b = (((p.centroid[axis] - lo) * scale) as usize).min(BINS - 1);
            counts[b] += 1;
            boxes[b].grow_box(&p.min, &p.max);
        }
        // Sweep from the right to get suffix areas, then from the left for the costs.
        let mut right_area = [0.0f32; BINS];
        let mut right_count = [0usize; BINS];
        let mut acc = Bounds::EMPTY;
        let mut cnt = 0;
        for b in (1..BINS).rev() {
            acc.grow_box(&boxes[b].min, &boxes[b].max);
            cnt += counts[b];
            right_area[b] = acc.half_area();
            right_count[b] = cnt;
        }
        let mut acc = Bounds::EMPTY;
        let mut cnt = 0;
        for b in 1..BINS {
            acc.grow_box(&boxes[b - 1].min, &boxes[b - 1].max);
            cnt += counts[b - 1];
            if cnt == 0 || right_count[b] == 0 {
                continue;
            }
            let cost = acc.half_area() * cnt as f32 + right_area[b] * right_count[b] as f32;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, b));
            }
        }
    }
    let parent_area = bounds.half_area().max(f32::MIN_POSITIVE);
    match best {
        Some((cost, axis, bin)) => {
            let split_cost = TRAVERSAL_COST + TRIANGLE_COST * cost / parent_area;
            let leaf_cost = TRIANGLE_COST * n as f32;
            if n <= MAX_LEAF && split_cost >= leaf_cost {
                return None;
            }
            let lo = centroids.min[axis];
            let scale = BINS as f32 / (centroids.max[axis] - lo);
            let mid = partition(prims, |p| ((((p.centroid[axis] - lo) * scale) as usize).min(BINS - 1)) < bin);
            if mid == 0 || mid == n {
                return median_split(prims, centroids);
            }
            Some((axis, mid))
        }
        None if n <= MAX_LEAF => None,
        // All centroids coincide: split by count so leaves stay small.
        None => median_split(prims, centroids),
    }
}

/// Splits at the median along the longest centroid axis (the fallback when binning
/// cannot separate the primitives).
fn median_split(prims: &mut [PrimRef], centroids: &Bounds) -> Option<(usize, usize)> {
    let n = prims.len();
    if n <= MAX_LEAF {
        return None;
    }
    let ext = [0, 1, 2].map(|k| centroids.max[k] - centroids.min[k]);
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = n / 2;
    prims.select_nth_unstable_by(mid, |a, b| a.centroid[axis].total_cmp(&b.centroid[axis]));
    Some((axis, mid))
}

/// In-place partition: elements satisfying `pred` first; returns their count.
fn partition(prims: &mut [PrimRef], pred: impl Fn(&PrimRef) -> bool) -> usize {
    let mut i = 0;
    for j in 0..prims.len() {
        if pred(&prims[j]) {
            prims.swap(i, j);
            i += 1;
        }
    }
    i
}

#[cfg(test)]
#[path = "bvh_tests.rs"]
mod tests;
