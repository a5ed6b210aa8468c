//! Regularisers of the TensoRF tensors (DESIGN §2.1): an L1 penalty on the density
//! components (sparsity: empty space stays empty) and total variation on the planes
//! (smoothness, important for real indoor captures with few views per surface).
//!
//! Both add `weight · ∂R/∂params` into a gradient buffer laid out like the tensor's
//! parameters and return `weight · R`.
//! * L1: R = Σ_modes mean|plane| + mean|line| (TensoRF's `density_L1`).
//! * TV: R = Σ_modes mean over channels of the squared differences of neighbouring plane
//!   values along each plane axis, each direction averaged over its pairs (TensoRF's
//!   `TVLoss` on the planes).

use engine::encodings::tensorf_vm::MODES;
use engine::TensorfVm;

/// L1 on every plane and line value; returns `weight · R`.
pub fn l1(vm: &TensorfVm, weight: f32, grads: &mut [f32]) -> f32 {
    if weight == 0.0 {
        return 0.0;
    }
    let mut loss = 0.0f64;
    for m in 0..3 {
        let (u, v, w) = MODES[m];
        let c = vm.components;
        let spans = [(vm.plane_offset(m), vm.res[u] * vm.res[v] * c), (vm.line_offset(m), vm.res[w] * c)];
        for (start, len) in spans {
            let k = weight / len as f32;
            for i in start..start + len {
                let p = vm.params[i];
                loss += (p.abs() * k) as f64;
                grads[i] += k * if p > 0.0 {
                    1.0
                } else if p < 0.0 {
                    -1.0
                } else {
                    0.0
                };
            }
        }
    }
    loss as f32
}

/// Total variation of the planes; returns `weight · R`.
pub fn tv(vm: &TensorfVm, weight: f32, grads: &mut [f32]) -> f32 {
    if weight == 0.0 {
        return 0.0;
    }
    let c = vm.components;
    let mut loss = 0.0f64;
    for m in 0..3 {
        let (u, v, _) = MODES[m];
        let (ru, rv) = (vm.res[u], vm.res[v]);
        let off = vm.plane_offset(m);
        let at = |j: usize, i: usize, k: usize| off + (j * ru + i) * c + k;
        // Differences along u (pairs (i, i+1)) and along v (pairs (j, j+1)).
        let ku = weight / ((ru - 1) * rv * c) as f32;
        let kv = weight / (ru * (rv - 1) * c) as f32;
        for j in 0..rv {
            for i in 0..ru {
                for k in 0..c {
                    let a = at(j, i, k);
                    if i + 1 < ru {
                        let b = at(j, i + 1, k);
                        let d = vm.params[b] - vm.params[a];
                        loss += (ku * d * d) as f64;
                        grads[b] += 2.0 * ku * d;
                        grads[a] -= 2.0 * ku * d;
                    }
                    if j + 1 < rv {
                        let b = at(j + 1, i, k);
                        let d = vm.params[b] - vm.params[a];
                        loss += (kv * d * d) as f64;
                        grads[b] += 2.0 * kv * d;
                        grads[a] -= 2.0 * kv * d;
                    }
                }
            }
        }
    }
    loss as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::gradcheck::{check, Tolerance};
    use std::cell::RefCell;

    fn check_reg(name: &str, f: fn(&TensorfVm, f32, &mut [f32]) -> f32) {
        let mut t = TensorfVm::new([4, 5, 3], 2, 0.5, 1);
        // Keep values away from |x|'s kink at 0, which finite differences cannot resolve.
        t.params.iter_mut().for_each(|p| *p += 0.05 * p.signum());
        let vm = RefCell::new(t);
        let params = vm.borrow().params.clone();
        let eval = |p: &[f32], _: &[f32]| {
            let mut v = vm.borrow_mut();
            v.params.copy_from_slice(p);
            let mut g = vec![0.0; p.len()];
            vec![f(&v, 0.7, &mut g)]
        };
        let analytic = |p: &[f32], _: &[f32], d: &[f32]| {
            let mut v = vm.borrow_mut();
            v.params.copy_from_slice(p);
            let mut g = vec![0.0; p.len()];
            f(&v, 0.7, &mut g);
            (g.iter().map(|x| x * d[0]).collect(), vec![])
        };
        check(name, &params, &[], eval, analytic, Tolerance { max_params: 64, ..Default::default() })
            .unwrap_or_else(|e| panic!("{e}"));
    }

    #[test]
    fn gradients_match_finite_differences() {
        check_reg("l1", l1);
        check_reg("tv", tv);
    }

    #[test]
    fn tv_is_zero_on_constant_planes() {
        let mut vm = TensorfVm::new([4, 4, 4], 2, 0.5, 2);
        vm.params.iter_mut().for_each(|p| *p = 0.3);
        let mut g = vec![0.0; vm.params.len()];
        assert_eq!(tv(&vm, 1.0, &mut g), 0.0);
        assert!(g.iter().all(|x| *x == 0.0));
    }
}
