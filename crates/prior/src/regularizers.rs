//! The regulariser of the TensoRF density tensor (DESIGN §2.1): an L1 penalty on its
//! components (sparsity: empty space stays empty), R = Σ_modes mean|plane| + mean|line|
//! (TensoRF's `density_L1`). It adds `weight · ∂R/∂params` into a gradient buffer laid out
//! like the tensor's parameters and returns `weight · R`. (TensoRF's total variation on the
//! planes measured no gain at this project's budgets: docs/experiments.)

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
    }
}
