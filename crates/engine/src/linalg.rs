//! Dense matrix products for the MLPs, through the `gemm` crate (built with its `x86-v4`
//! feature: it picks AVX-512, AVX2 or scalar kernels at run time, so the binary runs on any
//! x86-64). Matrices are described by row and column strides.

pub use gemm::Parallelism;

/// A strided view: element (r, c) is at `r * rs + c * cs`.
#[derive(Clone, Copy)]
pub struct View {
    pub rs: isize,
    pub cs: isize,
}

impl View {
    /// Row-major with `cols` columns.
    pub const fn rows(cols: usize) -> View {
        View { rs: cols as isize, cs: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub const fn transposed(cols: usize) -> View {
        View { rs: 1, cs: cols as isize }
    }
}

/// `dst (m×n) = [dst +] lhs (m×k) · rhs (k×n)`, single-threaded (callers parallelise over
/// chunks), `accumulate` adds to the current contents of `dst`.
///
/// Panics if a slice is too short for its view (a programming error, not user input).
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dv: View,
    accumulate: bool,
    lhs: &[f32],
    lv: View,
    rhs: &[f32],
    rv: View,
    parallelism: gemm::Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    let span =
        |v: View, r: usize, c: usize| (r.saturating_sub(1)) as isize * v.rs + (c.saturating_sub(1)) as isize * v.cs + 1;
    assert!(span(dv, m, n) as usize <= dst.len(), "matmul: destination too short");
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                for c in 0..n {
                    dst[(r as isize * dv.rs + c as isize * dv.cs) as usize] = 0.0;
                }
            }
        }
        return;
    }
    assert!(span(lv, m, k) as usize <= lhs.len(), "matmul: lhs too short");
    assert!(span(rv, k, n) as usize <= rhs.len(), "matmul: rhs too short");
    // SAFETY: the asserts above keep every addressed element inside the slices; dst does
    // not alias lhs or rhs (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dv.cs,
            dv.rs,
            accumulate,
            lhs.as_ptr(),
            lv.cs,
            lv.rs,
            rhs.as_ptr(),
            rv.cs,
            rv.rs,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Whether this CPU has AVX-512F (reported by benchmarks; `gemm` dispatches on its own).
pub fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_naive_product() {
        let (m, n, k) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.1 - 0.4).collect();
        let b: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.37).sin()).collect(); // stored n×k, used transposed
        let mut c = vec![1.0; m * n];
        matmul(
            m,
            n,
            k,
            &mut c,
            View::rows(n),
            true,
            &a,
            View::rows(k),
            &b,
            View::transposed(k),
            gemm::Parallelism::None,
        );
        for r in 0..m {
            for j in 0..n {
                let want: f32 = 1.0 + (0..k).map(|t| a[r * k + t] * b[j * k + t]).sum::<f32>();
                assert!((c[r * n + j] - want).abs() < 1e-5);
            }
        }
    }
}
