//! Meshes from scalar fields: marching cubes evaluated block by block, and clean-up.
//!
//! [`extract`] samples a field on a regular grid of `res` points per axis over a box, one
//! block of cells at a time (the field is called once per block with that block's
//! `(B+1)³` points, so memory is bounded by the block and the output, never by `res³`),
//! in parallel over blocks. Vertices are identified by the grid edge they lie on, so
//! blocks agree on shared vertices; the output is put in a canonical order (vertices by
//! edge, triangles by cell), so it is identical for any block size and thread count.
//! The surface is watertight wherever it does not leave the box, and its triangles are
//! oriented with the field's gradient (from values below the iso-level towards values
//! above it). See [`cases`] for how the case table is derived.

pub mod cases;
pub mod quadric;
pub mod simplify;

use geom::TriMesh;
use rayon::prelude::*;
use std::sync::OnceLock;

/// A regular grid of sample points: `res[a]` points along axis `a` from `min` to `max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub res: [usize; 3],
}

impl Grid {
    /// A grid over a box with `n` points along its longest side and the same spacing
    /// (as close as whole numbers allow) along the others.
    pub fn over(min: [f64; 3], max: [f64; 3], n: usize) -> Self {
        let ext = [max[0] - min[0], max[1] - min[1], max[2] - min[2]];
        let longest = ext.iter().cloned().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        let h = longest / (n.max(2) - 1) as f64;
        let res = ext.map(|e| ((e / h).round() as usize + 1).max(2));
        Grid { min, max, res }
    }

    pub fn point(&self, i: usize, j: usize, k: usize) -> [f32; 3] {
        let at = |a: usize, i: usize| {
            let t = i as f64 / (self.res[a] - 1) as f64;
            (self.min[a] + (self.max[a] - self.min[a]) * t) as f32
        };
        [at(0, i), at(1, j), at(2, k)]
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("grid needs at least 2 points per axis and a box with positive size (got {res:?} over {min:?}..{max:?})")]
    BadGrid { res: [usize; 3], min: [f64; 3], max: [f64; 3] },
    #[error("a grid of {res:?} points has more points than marching cubes can number (at most 2^59)")]
    GridTooLarge { res: [usize; 3] },
    #[error("the field returned {0} non-finite values (NaN or infinity); the model is broken")]
    NonFinite(usize),
    #[error("block size must be at least 1")]
    BadBlock,
}

/// Options of [`extract`].
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Cells per block side (the field is evaluated on `(block + 1)³` points at a time).
    pub block: usize,
    /// The surface is the level set `f = iso`.
    pub iso: f32,
}

impl Default for Options {
    fn default() -> Self {
        Options { block: 64, iso: 0.0 }
    }
}

fn table() -> &'static cases::CaseTable {
    static T: OnceLock<cases::CaseTable> = OnceLock::new();
    T.get_or_init(cases::CaseTable::build)
}

/// What one block produced: vertices keyed by grid edge, triangles keyed by cell.
struct BlockOut {
    verts: Vec<(u64, [f32; 3])>,
    tris: Vec<(u64, [u64; 3])>,
    non_finite: usize,
}

/// Marching cubes of `field` over `grid`. `field(points, values)` fills one value per
/// point; it is called from several threads at once with different blocks.
pub fn extract<F>(grid: &Grid, opts: Options, field: F) -> Result<TriMesh, MeshError>
where
    F: Fn(&[[f32; 3]], &mut [f32]) + Sync,
{
    let [rx, ry, rz] = grid.res;
    let bad = rx < 2 || ry < 2 || rz < 2 || (0..3).any(|a| !(grid.max[a] > grid.min[a]));
    if bad {
        return Err(MeshError::BadGrid { res: grid.res, min: grid.min, max: grid.max });
    }
    if opts.block == 0 {
        return Err(MeshError::BadBlock);
    }
    // Keys number grid points ×3 (edges) and cells ×16 (triangles): they must fit a u64.
    let points = [rx, ry, rz].iter().try_fold(1u64, |acc, &r| acc.checked_mul(r as u64));
    if points.is_none_or(|p| p > 1 << 59) {
        return Err(MeshError::GridTooLarge { res: grid.res });
    }
    let b = opts.block;
    let nb = [(rx - 1).div_ceil(b), (ry - 1).div_ceil(b), (rz - 1).div_ceil(b)];
    // Blocks are numbered, not listed, and only those with triangles (or bad values) are
    // kept: memory follows the output, not the grid (a list of every block of a
    // 100 000-point grid alone is gigabytes).
    let parts: Vec<BlockOut> = (0..nb[0] * nb[1] * nb[2])
        .into_par_iter()
        .map(|i| run_block(grid, opts, [i % nb[0], i / nb[0] % nb[1], i / (nb[0] * nb[1])], &field))
        .filter(|p| p.non_finite > 0 || !p.tris.is_empty())
        .collect();
    let non_finite: usize = parts.iter().map(|p| p.non_finite).sum();
    if non_finite > 0 {
        return Err(MeshError::NonFinite(non_finite));
    }
    let mut verts: Vec<(u64, [f32; 3])> = parts.iter().flat_map(|p| p.verts.iter().copied()).collect();
    verts.par_sort_unstable_by_key(|v| v.0);
    verts.dedup_by_key(|v| v.0);
    let mut tris: Vec<(u64, [u64; 3])> = parts.into_iter().flat_map(|p| p.tris).collect();
    tris.par_sort_by_key(|t| t.0);
    let index = |key: u64| verts.binary_search_by_key(&key, |v| v.0).expect("every triangle corner is a vertex") as u32;
    let faces: Vec<[u32; 3]> = tris.par_iter().map(|(_, t)| t.map(index)).collect();
    Ok(TriMesh { vertices: verts.into_iter().map(|v| v.1).collect(), faces, ..Default::default() })
}

fn run_block<F>(grid: &Grid, opts: Options, bi: [usize; 3], field: &F) -> BlockOut
where
    F: Fn(&[[f32; 3]], &mut [f32]) + Sync,
{
    let [rx, ry, _] = grid.res;
    let b = opts.block;
    let lo = bi.map(|i| i * b);
    let hi = [0, 1, 2].map(|a| (lo[a] + b).min(grid.res[a] - 1)); // last point index, inclusive
    let n = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1];
    let mut pts = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in lo[2]..=hi[2] {
        for j in lo[1]..=hi[1] {
            for i in lo[0]..=hi[0] {
                pts.push(grid.point(i, j, k));
            }
        }
    }
    let mut vals = vec![0.0f32; pts.len()];
    field(&pts, &mut vals);
    let non_finite = vals.iter().filter(|v| !v.is_finite()).count();
    let mut out = BlockOut { verts: Vec::new(), tris: Vec::new(), non_finite };
    if non_finite > 0 {
        return out;
    }
    let local = |i: usize, j: usize, k: usize| ((k - lo[2]) * n[1] + (j - lo[1])) * n[0] + (i - lo[0]);
    let key_of_point = |i: usize, j: usize, k: usize| ((k * ry + j) * rx + i) as u64;
    let t = table();
    let iso = opts.iso;
    for k in lo[2]..hi[2] {
        for j in lo[1]..hi[1] {
            for i in lo[0]..hi[0] {
                let corner = |c: u8| (i + (c & 1) as usize, j + ((c >> 1) & 1) as usize, k + ((c >> 2) & 1) as usize);
                let mut case = 0u8;
                for c in 0..8u8 {
                    let (x, y, z) = corner(c);
                    if vals[local(x, y, z)] < iso {
                        case |= 1 << c;
                    }
                }
                let tris = &t.triangles[case as usize];
                if tris.is_empty() {
                    continue;
                }
                let cell = key_of_point(i, j, k);
                let mut edge_key = [u64::MAX; 12];
                for (m, tri) in tris.iter().enumerate() {
                    let mut keys = [0u64; 3];
                    for (slot, &e) in tri.iter().enumerate() {
                        if edge_key[e as usize] == u64::MAX {
                            let (c0, c1) = cases::EDGES[e as usize];
                            let axis = (e / 4) as u64;
                            let (p0, p1) = (corner(c0), corner(c1));
                            let key = key_of_point(p0.0, p0.1, p0.2) * 3 + axis;
                            let (v0, v1) = (vals[local(p0.0, p0.1, p0.2)], vals[local(p1.0, p1.1, p1.2)]);
                            let s = ((iso - v0) / (v1 - v0)).clamp(0.0, 1.0);
                            let (a, bq) = (grid.point(p0.0, p0.1, p0.2), grid.point(p1.0, p1.1, p1.2));
                            let pos = [0, 1, 2].map(|d| a[d] + (bq[d] - a[d]) * s);
                            out.verts.push((key, pos));
                            edge_key[e as usize] = key;
                        }
                        keys[slot] = edge_key[e as usize];
                    }
                    out.tris.push((cell * 16 + m as u64, keys));
                }
            }
        }
    }
    out
}

/// Peak bytes per output triangle of [`extract`] and of writing its mesh: the blocks'
/// keyed triangles (32 B) and vertices (24 B, about one per two triangles) while they are
/// gathered and sorted, the gathered copies and their growth, the final faces (12 B) and
/// vertices, vertex colours and the PLY buffer, with some room for the vector growth.
pub const BYTES_PER_FACE: u64 = 128;

/// The pilot resolution [`faces_at`] scales from.
pub const PILOT_RESOLUTION: usize = 64;

/// The number of triangles at `res` points per side estimated from `pilot_faces`
/// triangles at `pilot_res`: a surface's triangle count grows with the square of the
/// resolution (its area in cells). Rounded up; at least `pilot_faces`.
pub fn faces_at(res: usize, pilot_res: usize, pilot_faces: usize) -> u64 {
    let ratio = (res.max(2) - 1) as f64 / (pilot_res.max(2) - 1) as f64;
    let faces = (pilot_faces as f64 * ratio * ratio).ceil();
    if faces >= u64::MAX as f64 {
        u64::MAX
    } else {
        (faces as u64).max(pilot_faces as u64)
    }
}

/// Peak bytes of extracting and writing a mesh of `faces` triangles; `None` beyond `u64`.
pub fn output_bytes(faces: u64) -> Option<u64> {
    faces.checked_mul(BYTES_PER_FACE)
}

/// Keeps the connected pieces (faces joined through shared vertices) with at least
/// `min_fraction` of the largest piece's faces; returns the mesh and how many pieces went.
/// Unused vertices are dropped; colours and normals follow their vertices.
pub fn remove_small_components(mesh: &TriMesh, min_fraction: f64) -> (TriMesh, usize) {
    let nv = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..nv as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for f in &mesh.faces {
        let a = find(&mut parent, f[0]);
        for &v in &f[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let root_of_face: Vec<u32> = mesh.faces.iter().map(|f| find(&mut parent, f[0])).collect();
    let mut count = std::collections::HashMap::<u32, usize>::new();
    for &r in &root_of_face {
        *count.entry(r).or_default() += 1;
    }
    let largest = count.values().copied().max().unwrap_or(0);
    let keep_root = |r: u32| count[&r] as f64 >= min_fraction * largest as f64;
    let removed = count.keys().filter(|&&r| !keep_root(r)).count();
    let keep: Vec<bool> = root_of_face.iter().map(|&r| keep_root(r)).collect();
    (mesh.keep_faces(&keep), removed)
}

/// Whether every edge is shared by exactly two faces that traverse it in opposite
/// directions (a closed, consistently oriented surface). Returns the number of edges that
/// are not.
pub fn open_or_misoriented_edges(mesh: &TriMesh) -> usize {
    let mut edges = std::collections::HashMap::<(u32, u32), i32>::new();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            // +1 for a→b with a < b, −1 for the reverse; a closed oriented edge sums to 0
            // over exactly two uses.
            let (key, s) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
            *edges.entry(key).or_default() += s * 1000 + 1;
        }
    }
    edges.values().filter(|&&v| v != 2).count()
}
