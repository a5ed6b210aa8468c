//! Per-ray terms of the prior's training beside the colour loss (the random or learned
//! background is composited by `render::environment::composite`), as small functions with
//! their gradients (checked against finite differences in `tests/terms.rs`).

/// Depth supervision: `weight`·|D − t| summed over the rays with a target t, and its
/// gradient with respect to each ray's rendered depth D (zero for rays without one).
pub fn depth_l1(depth: &[f32], targets: &[Option<f32>], weight: f32) -> (f64, Vec<f32>) {
    let mut loss = 0.0f64;
    let grad = depth
        .iter()
        .enumerate()
        .map(|(r, d)| match targets.get(r).copied().flatten() {
            Some(t) => {
                loss += (weight * (d - t).abs()) as f64;
                weight * (d - t).signum()
            }
            None => 0.0,
        })
        .collect();
    (loss, grad)
}

/// Free space ahead of a surface the photographs pin: the opacity a ray gathers before its
/// cut (the plane sweep's depth for its pixel, less a margin), 1 − T there.
/// The free-space term with a given cut per ray (`cuts[r]`, a ray parameter; NaN: the ray
/// is skipped): `weight`·Σ wᵢ over the samples before it that are not `protected`
/// (per sample; empty: none is), with its gradient added to `d_w`. Returns the summed loss.
pub fn free_space_before(
    offsets: &[u32],
    t: &[f32],
    weights: &[f32],
    cuts: &[f32],
    protected: &[bool],
    weight: f32,
    d_w: &mut [f32],
) -> f64 {
    let mut loss = 0.0f64;
    for (r, &cut) in cuts.iter().enumerate().take(offsets.len().saturating_sub(1)) {
        if cut.is_nan() {
            continue;
        }
        let (a, b) = (offsets[r] as usize, offsets[r + 1] as usize);
        let p = protected.get(a..b).unwrap_or(&[]);
        loss += carve(&t[a..b], &weights[a..b], cut, p, weight, &mut d_w[a..b]);
    }
    loss
}

/// One ray's samples (in order of t) before `cut`: their weighted opacity and gradient.
fn carve(t: &[f32], weights: &[f32], cut: f32, protected: &[bool], weight: f32, d_w: &mut [f32]) -> f64 {
    let mut loss = 0.0f64;
    for i in 0..t.len() {
        if t[i] >= cut {
            break;
        }
        if protected.get(i).copied().unwrap_or(false) {
            continue;
        }
        loss += (weight * weights[i]) as f64;
        d_w[i] += weight;
    }
    loss
}

/// Cells of the box near points the plane sweep found on textured surfaces, which the
/// free-space term leaves alone: a thin surface (a table top, a shelf) is blurred over a
/// voxel or two of the grid, and every ray that passes close to it on its way to a surface
/// behind would otherwise carve that blur away, until nothing is left of it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "ProtectedCells", into = "ProtectedCells")]
pub struct Protected {
    min: [f32; 3],
    cell: f32,
    dims: [usize; 3],
    bits: Vec<bool>,
}

/// [`Protected`] as a checkpoint stores it: the indices of its protected cells.
#[derive(serde::Serialize, serde::Deserialize)]
struct ProtectedCells {
    min: [f32; 3],
    cell: f32,
    dims: [usize; 3],
    cells: Vec<u32>,
}

impl From<Protected> for ProtectedCells {
    fn from(p: Protected) -> Self {
        let cells = p.bits.iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i as u32).collect();
        ProtectedCells { min: p.min, cell: p.cell, dims: p.dims, cells }
    }
}

impl From<ProtectedCells> for Protected {
    fn from(c: ProtectedCells) -> Self {
        let dims = c.dims.map(|d| d.clamp(1, 1024));
        let mut bits = vec![false; dims[0] * dims[1] * dims[2]];
        for i in c.cells {
            if let Some(b) = bits.get_mut(i as usize) {
                *b = true;
            }
        }
        Protected { min: c.min, cell: c.cell, dims, bits }
    }
}

impl Protected {
    /// An empty set over the box `min..max` (normalised frame) in cubes of side `cell`.
    pub fn new(min: [f32; 3], max: [f32; 3], cell: f32) -> Self {
        let dims = [0, 1, 2].map(|k| (((max[k] - min[k]) / cell).ceil() as usize).clamp(1, 1024));
        Protected { min, cell, dims, bits: vec![false; dims[0] * dims[1] * dims[2]] }
    }

    /// Position in `bits` of the cell with integer coordinates `c`.
    fn flat(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    fn index(&self, p: &[f32]) -> Option<[usize; 3]> {
        let mut i = [0usize; 3];
        for k in 0..3 {
            let c = ((p[k] - self.min[k]) / self.cell).floor();
            if !(c >= 0.0 && (c as usize) < self.dims[k]) {
                return None;
            }
            i[k] = c as usize;
        }
        Some(i)
    }

    /// Protects the cell of `p` and its 26 neighbours.
    pub fn insert(&mut self, p: [f32; 3]) {
        let Some(c) = self.index(&p) else { return };
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let q = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                    if (0..3).all(|k| q[k] >= 0 && (q[k] as usize) < self.dims[k]) {
                        let j = self.flat(q.map(|v| v as usize));
                        self.bits[j] = true;
                    }
                }
            }
        }
    }

    /// Whether each of `positions` (m × 3) lies in a protected cell.
    pub fn contains(&self, positions: &[f32]) -> Vec<bool> {
        positions.chunks_exact(3).map(|p| self.index(p).is_some_and(|c| self.bits[self.flat(c)])).collect()
    }

    /// Share of the cells protected.
    pub fn share(&self) -> f64 {
        self.bits.iter().filter(|b| **b).count() as f64 / self.bits.len().max(1) as f64
    }
}
