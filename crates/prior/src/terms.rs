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
///
/// An occupancy grid of cubes of side `cell` from the box's lower corner, its box grown to a
/// whole number of cubes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "ProtectedCells", into = "ProtectedCells")]
pub struct Protected {
    cell: f32,
    grid: render::OccupancyGrid,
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
        let g = &p.grid;
        let cells = (0..g.num_cells()).filter(|&i| g.get(g.cell_coords(i))).map(|i| i as u32).collect();
        ProtectedCells { min: g.bounds().min, cell: p.cell, dims: g.resolution().map(|r| r as usize), cells }
    }
}

impl TryFrom<ProtectedCells> for Protected {
    type Error = render::RenderError;
    fn try_from(c: ProtectedCells) -> Result<Self, Self::Error> {
        let mut p = Protected::with_dims(c.min, c.cell, c.dims.map(|d| d.clamp(1, 1024)))?;
        for i in c.cells {
            if (i as usize) < p.grid.num_cells() {
                p.grid.set(p.grid.cell_coords(i as usize), true);
            }
        }
        Ok(p)
    }
}

impl Protected {
    /// An empty set over the box `min..max` (normalised frame) in cubes of side `cell`.
    pub fn new(min: [f32; 3], max: [f32; 3], cell: f32) -> Result<Self, render::RenderError> {
        let dims = [0, 1, 2].map(|k| (((max[k] - min[k]) / cell).ceil() as usize).clamp(1, 1024));
        Self::with_dims(min, cell, dims)
    }

    fn with_dims(min: [f32; 3], cell: f32, dims: [usize; 3]) -> Result<Self, render::RenderError> {
        let max = [0, 1, 2].map(|k| min[k] + dims[k] as f32 * cell);
        let grid = render::OccupancyGrid::empty(render::Aabb32 { min, max }, dims.map(|d| d as u32))?;
        Ok(Protected { cell, grid })
    }

    /// Protects the cell of `p` and its 26 neighbours.
    pub fn insert(&mut self, p: [f32; 3]) {
        let Some(c) = self.grid.cell_of(p) else { return };
        let res = self.grid.resolution();
        for dz in 0..3 {
            for dy in 0..3 {
                for dx in 0..3 {
                    // One past the neighbour's coordinates, so that the cell below 0 is 0.
                    let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                    if (0..3).all(|k| (1..=res[k]).contains(&q[k])) {
                        self.grid.set(q.map(|v| v - 1), true);
                    }
                }
            }
        }
    }

    /// Whether each of `positions` (m × 3) lies in a protected cell.
    pub fn contains(&self, positions: &[f32]) -> Vec<bool> {
        positions.chunks_exact(3).map(|p| self.grid.is_occupied([p[0], p[1], p[2]])).collect()
    }

    /// Share of the cells protected.
    pub fn share(&self) -> f64 {
        self.grid.count_occupied() as f64 / self.grid.num_cells() as f64
    }
}
