//! TensoRF's vector–matrix (VM) decomposition: three plane × line pairs
//! (plane XY × line Z, plane XZ × line Y, plane YZ × line X), each with `components`
//! channels. Feature `m·C + c` of a point is `P_m,c(u, v) · L_m,c(w)` with bilinear plane
//! and linear line interpolation, so the output has `3·C` values: summed it is TensoRF's
//! density feature, multiplied by a basis matrix its appearance feature.
//!
//! Storage is channel-last (`[v][u][c]` planes, `[w][c]` lines) so one interpolation reads
//! contiguous channels. Resolutions are given in vertices per axis (TensoRF's `gridSize`),
//! and may differ per axis.

use super::{Encoding, Rng};

/// The (plane u axis, plane v axis, line axis) of each mode.
pub const MODES: [(usize, usize, usize); 3] = [(0, 1, 2), (0, 2, 1), (1, 2, 0)];

#[derive(Debug, Clone)]
pub struct TensorfVm {
    /// Vertices per axis (x, y, z), each ≥ 2.
    pub res: [usize; 3],
    pub components: usize,
    /// Planes then lines, mode by mode: see [`TensorfVm::plane_offset`], [`TensorfVm::line_offset`].
    pub params: Vec<f32>,
}

/// Linear position of x ∈ [0, 1] over `n` vertices: lower vertex, fraction, inside flag.
#[inline(always)]
fn lin(x: f32, n: usize) -> (usize, f32, bool) {
    let p = x * (n - 1) as f32;
    if !(p > 0.0) {
        return (0, 0.0, false);
    }
    if p >= (n - 1) as f32 {
        return (n - 2, 1.0, false);
    }
    let i = (p as usize).min(n - 2);
    (i, p - i as f32, true)
}

impl TensorfVm {
    /// Components initialised uniformly in [−scale, scale] (TensoRF: 0.1 for both).
    pub fn new(res: [usize; 3], components: usize, scale: f32, seed: u64) -> Self {
        let res = res.map(|r| r.max(2));
        let mut t = TensorfVm { res, components, params: Vec::new() };
        let n = t.total_len();
        let mut rng = Rng::new(seed);
        t.params = (0..n).map(|_| rng.range(-scale, scale)).collect();
        crate::alloc::advise_huge(&t.params);
        t
    }

    fn plane_len(&self, m: usize) -> usize {
        let (u, v, _) = MODES[m];
        self.res[u] * self.res[v] * self.components
    }

    fn line_len(&self, m: usize) -> usize {
        self.res[MODES[m].2] * self.components
    }

    fn total_len(&self) -> usize {
        (0..3).map(|m| self.plane_len(m) + self.line_len(m)).sum()
    }

    pub fn plane_offset(&self, m: usize) -> usize {
        (0..m).map(|k| self.plane_len(k)).sum()
    }

    pub fn line_offset(&self, m: usize) -> usize {
        (0..3).map(|k| self.plane_len(k)).sum::<usize>() + (0..m).map(|k| self.line_len(k)).sum::<usize>()
    }

    /// Resamples every plane and line to a new resolution (bilinear / linear), as TensoRF's
    /// resolution growth does; features keep their values at the same positions.
    pub fn resample(&self, res: [usize; 3]) -> TensorfVm {
        self.resample_region([0.0; 3], [1.0; 3], res)
    }

    /// Resamples the part `[lo, hi]` (in this tensor's unit coordinates, per axis) onto a new
    /// tensor of `res` vertices covering exactly that part — TensoRF's box shrinking, with
    /// bilinear / linear interpolation so a shrunk box keeps the field's values.
    pub fn resample_region(&self, lo: [f32; 3], hi: [f32; 3], res: [usize; 3]) -> TensorfVm {
        let res = res.map(|r| r.max(2));
        let c = self.components;
        let mut out = TensorfVm { res, components: c, params: vec![0.0; 0] };
        out.params = vec![0.0; out.total_len()];
        // Unit coordinate along `axis` of the new tensor's vertex `i`, in the old tensor.
        let coord = |axis: usize, i: usize| lo[axis] + (hi[axis] - lo[axis]) * i as f32 / (res[axis] - 1) as f32;
        for m in 0..3 {
            let (u, v, w) = MODES[m];
            let (po_old, po_new) = (self.plane_offset(m), out.plane_offset(m));
            for j in 0..res[v] {
                let (j0, fj, _) = lin(coord(v, j), self.res[v]);
                for i in 0..res[u] {
                    let (i0, fi, _) = lin(coord(u, i), self.res[u]);
                    for k in 0..c {
                        let at = |jj: usize, ii: usize| self.params[po_old + (jj * self.res[u] + ii) * c + k];
                        let val = (1.0 - fj) * ((1.0 - fi) * at(j0, i0) + fi * at(j0, i0 + 1))
                            + fj * ((1.0 - fi) * at(j0 + 1, i0) + fi * at(j0 + 1, i0 + 1));
                        out.params[po_new + (j * res[u] + i) * c + k] = val;
                    }
                }
            }
            let (lo_old, lo_new) = (self.line_offset(m), out.line_offset(m));
            for i in 0..res[w] {
                let (i0, f, _) = lin(coord(w, i), self.res[w]);
                for k in 0..c {
                    out.params[lo_new + i * c + k] =
                        (1.0 - f) * self.params[lo_old + i0 * c + k] + f * self.params[lo_old + (i0 + 1) * c + k];
                }
            }
        }
        crate::alloc::advise_huge(&out.params);
        out
    }

    /// Parameter gradient of one mode into that mode's plane and line slices. Components
    /// are processed in blocks of 16 (one AVX-512 register) with slices, so the loops
    /// vectorise.
    fn backward_mode(&self, m: usize, x: &[f32], d_out: &[f32], d_plane: &mut [f32], d_line: &mut [f32]) {
        const B: usize = 16;
        let c = self.components;
        let (u, v, w) = MODES[m];
        let plane = &self.params[self.plane_offset(m)..self.plane_offset(m) + self.plane_len(m)];
        let line = &self.params[self.line_offset(m)..self.line_offset(m) + self.line_len(m)];
        let ru = self.res[u];
        for (p, g) in x.chunks_exact(3).zip(d_out.chunks_exact(3 * c)) {
            let gm = &g[m * c..m * c + c];
            let (iu, fu, _) = lin(p[u], self.res[u]);
            let (iv, fv, _) = lin(p[v], self.res[v]);
            let (iw, fw, _) = lin(p[w], self.res[w]);
            let idx =
                [(iv * ru + iu) * c, (iv * ru + iu + 1) * c, ((iv + 1) * ru + iu) * c, ((iv + 1) * ru + iu + 1) * c];
            let wts = [(1.0 - fv) * (1.0 - fu), (1.0 - fv) * fu, fv * (1.0 - fu), fv * fu];
            let (l0, l1) = (iw * c, (iw + 1) * c);
            let mut k0 = 0;
            while k0 < c {
                let nb = B.min(c - k0);
                let mut gl = [0.0f32; B];
                let mut gp0 = [0.0f32; B];
                let mut gp1 = [0.0f32; B];
                {
                    let (a, b) = (&line[l0 + k0..l0 + k0 + nb], &line[l1 + k0..l1 + k0 + nb]);
                    let q: [&[f32]; 4] = [
                        &plane[idx[0] + k0..idx[0] + k0 + nb],
                        &plane[idx[1] + k0..idx[1] + k0 + nb],
                        &plane[idx[2] + k0..idx[2] + k0 + nb],
                        &plane[idx[3] + k0..idx[3] + k0 + nb],
                    ];
                    let gk = &gm[k0..k0 + nb];
                    for k in 0..nb {
                        let li = (1.0 - fw) * a[k] + fw * b[k];
                        let pl = wts[0] * q[0][k] + wts[1] * q[1][k] + wts[2] * q[2][k] + wts[3] * q[3][k];
                        gl[k] = gk[k] * li;
                        gp0[k] = gk[k] * (1.0 - fw) * pl;
                        gp1[k] = gk[k] * fw * pl;
                    }
                }
                for qd in 0..4 {
                    let d = &mut d_plane[idx[qd] + k0..idx[qd] + k0 + nb];
                    for k in 0..nb {
                        d[k] += gl[k] * wts[qd];
                    }
                }
                let d = &mut d_line[l0 + k0..l0 + k0 + nb];
                for k in 0..nb {
                    d[k] += gp0[k];
                }
                let d = &mut d_line[l1 + k0..l1 + k0 + nb];
                for k in 0..nb {
                    d[k] += gp1[k];
                }
                k0 += nb;
            }
        }
    }

    /// The mode-`m` slices (plane, line) of a gradient buffer laid out like `params`.
    pub fn split_modes<'a>(&self, d_params: &'a mut [f32]) -> Vec<(usize, &'a mut [f32], &'a mut [f32])> {
        let (planes, lines) = d_params.split_at_mut(self.line_offset(0));
        let (p0, rest) = planes.split_at_mut(self.plane_len(0));
        let (p1, p2) = rest.split_at_mut(self.plane_len(1));
        let (l0, rest) = lines.split_at_mut(self.line_len(0));
        let (l1, l2) = rest.split_at_mut(self.line_len(1));
        vec![(0, p0, l0), (1, p1, l1), (2, p2, l2)]
    }

    /// Parameter backward parallel over the three modes (each owns its plane and line, so
    /// no per-thread copies of the tables are needed).
    pub fn backward_modes(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32]) {
        use rayon::prelude::*;
        self.split_modes(d_params).into_par_iter().for_each(|(m, dp, dl)| self.backward_mode(m, x, d_out, dp, dl));
    }

    /// Parameter backward of several VMs over the same points at once (TensoRF's density
    /// and appearance tensors), all their modes as one pool of tasks so the threads stay
    /// balanced (an appearance mode is 3× a density mode).
    pub fn backward_modes_many(jobs: &mut [(&TensorfVm, &[f32], &[f32], &mut [f32])]) {
        use rayon::prelude::*;
        let mut tasks = Vec::new();
        for (vm, x, d_out, d_params) in jobs.iter_mut() {
            let (vm, x, d_out) = (*vm, *x, *d_out);
            for (m, dp, dl) in vm.split_modes(d_params) {
                tasks.push((vm, x, d_out, m, dp, dl));
            }
        }
        // Largest tasks first, so the last ones to run are the small ones.
        tasks.sort_by_key(|t| std::cmp::Reverse(t.0.components * t.0.res[MODES[t.3].2]));
        tasks
            .into_par_iter()
            .with_max_len(1)
            .for_each(|(vm, x, d_out, m, dp, dl)| vm.backward_mode(m, x, d_out, dp, dl));
    }

    /// Forward over points in parallel chunks.
    pub fn forward_parallel(&self, x: &[f32], out: &mut [f32]) {
        use rayon::prelude::*;
        let od = 3 * self.components;
        x.par_chunks(3 * 1024).zip(out.par_chunks_mut(od * 1024)).for_each(|(xc, oc)| self.forward(xc, oc));
    }

    /// Sum of all `3·C` features of each point (TensoRF's density feature), written to `out`.
    pub fn forward_sum(&self, x: &[f32], out: &mut [f32]) {
        let mut buf = vec![0.0; 3 * self.components];
        for (p, o) in x.chunks_exact(3).zip(out.iter_mut()) {
            self.forward(p, &mut buf);
            *o = buf.iter().sum();
        }
    }
}

impl Encoding for TensorfVm {
    fn input_dim(&self) -> usize {
        3
    }

    fn output_dim(&self) -> usize {
        3 * self.components
    }

    fn params(&self) -> &[f32] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn forward(&self, x: &[f32], out: &mut [f32]) {
        let c = self.components;
        for (p, o) in x.chunks_exact(3).zip(out.chunks_exact_mut(3 * c)) {
            for m in 0..3 {
                let (u, v, w) = MODES[m];
                let (iu, fu, _) = lin(p[u], self.res[u]);
                let (iv, fv, _) = lin(p[v], self.res[v]);
                let (iw, fw, _) = lin(p[w], self.res[w]);
                let po = self.plane_offset(m);
                let ru = self.res[u];
                let p00 = &self.params[po + (iv * ru + iu) * c..][..c];
                let p01 = &self.params[po + (iv * ru + iu + 1) * c..][..c];
                let p10 = &self.params[po + ((iv + 1) * ru + iu) * c..][..c];
                let p11 = &self.params[po + ((iv + 1) * ru + iu + 1) * c..][..c];
                let lo = self.line_offset(m);
                let l0 = &self.params[lo + iw * c..][..c];
                let l1 = &self.params[lo + (iw + 1) * c..][..c];
                let (w00, w01, w10, w11) = ((1.0 - fv) * (1.0 - fu), (1.0 - fv) * fu, fv * (1.0 - fu), fv * fu);
                let om = &mut o[m * c..m * c + c];
                for k in 0..c {
                    let pl = w00 * p00[k] + w01 * p01[k] + w10 * p10[k] + w11 * p11[k];
                    let li = (1.0 - fw) * l0[k] + fw * l1[k];
                    om[k] = pl * li;
                }
            }
        }
    }

    fn backward(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32], mut d_x: Option<&mut [f32]>) {
        let c = self.components;
        for (i, (p, g)) in x.chunks_exact(3).zip(d_out.chunks_exact(3 * c)).enumerate() {
            let mut dx = [0.0f32; 3];
            for m in 0..3 {
                let (u, v, w) = MODES[m];
                let (iu, fu, inu) = lin(p[u], self.res[u]);
                let (iv, fv, inv) = lin(p[v], self.res[v]);
                let (iw, fw, inw) = lin(p[w], self.res[w]);
                let po = self.plane_offset(m);
                let lo = self.line_offset(m);
                let ru = self.res[u];
                let idx = [
                    po + (iv * ru + iu) * c,
                    po + (iv * ru + iu + 1) * c,
                    po + ((iv + 1) * ru + iu) * c,
                    po + ((iv + 1) * ru + iu + 1) * c,
                ];
                let wts = [(1.0 - fv) * (1.0 - fu), (1.0 - fv) * fu, fv * (1.0 - fu), fv * fu];
                let (l0, l1) = (lo + iw * c, lo + (iw + 1) * c);
                let gm = &g[m * c..m * c + c];
                for k in 0..c {
                    let pv = [
                        self.params[idx[0] + k],
                        self.params[idx[1] + k],
                        self.params[idx[2] + k],
                        self.params[idx[3] + k],
                    ];
                    let pl = wts[0] * pv[0] + wts[1] * pv[1] + wts[2] * pv[2] + wts[3] * pv[3];
                    let li = (1.0 - fw) * self.params[l0 + k] + fw * self.params[l1 + k];
                    let gk = gm[k];
                    if gk == 0.0 {
                        continue;
                    }
                    for q in 0..4 {
                        d_params[idx[q] + k] += gk * wts[q] * li;
                    }
                    d_params[l0 + k] += gk * (1.0 - fw) * pl;
                    d_params[l1 + k] += gk * fw * pl;
                    // ∂pl/∂fu = (1−fv)(p01−p00) + fv(p11−p10); ∂pl/∂fv = (1−fu)(p10−p00) + fu(p11−p01)
                    let dfu = (1.0 - fv) * (pv[1] - pv[0]) + fv * (pv[3] - pv[2]);
                    let dfv = (1.0 - fu) * (pv[2] - pv[0]) + fu * (pv[3] - pv[1]);
                    let dfw = self.params[l1 + k] - self.params[l0 + k];
                    if inu {
                        dx[u] += gk * li * dfu * (self.res[u] - 1) as f32;
                    }
                    if inv {
                        dx[v] += gk * li * dfv * (self.res[v] - 1) as f32;
                    }
                    if inw {
                        dx[w] += gk * pl * dfw * (self.res[w] - 1) as f32;
                    }
                }
            }
            if let Some(d_x) = d_x.as_deref_mut() {
                d_x[i * 3..i * 3 + 3].copy_from_slice(&dx);
            }
        }
    }
}
