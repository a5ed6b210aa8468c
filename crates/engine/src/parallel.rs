//! Parallel loops over chunks of work with per-thread gradient buffers, reduced at the end.

use rayon::prelude::*;
use std::ops::Range;

/// Runs `f(range, state, grad)` over `0..n` in chunks of `chunk` items, in parallel. Each
/// rayon task owns a `state` (scratch memory, from `init`) and a zeroed gradient buffer of
/// `grad_len` values; the buffers are summed and returned.
pub fn chunked_gradients<S, I, F>(n: usize, chunk: usize, grad_len: usize, init: I, f: F) -> Vec<f32>
where
    S: Send,
    I: Fn() -> S + Sync + Send,
    F: Fn(Range<usize>, &mut S, &mut [f32]) + Sync + Send,
{
    let chunks = n.div_ceil(chunk.max(1));
    (0..chunks)
        .into_par_iter()
        .fold(
            || (init(), vec![0.0f32; grad_len]),
            |(mut s, mut g), c| {
                let r = c * chunk..((c + 1) * chunk).min(n);
                f(r, &mut s, &mut g);
                (s, g)
            },
        )
        .map(|(_, g)| g)
        .reduce(
            || vec![0.0f32; grad_len],
            |mut a, b| {
                add_assign(&mut a, &b);
                a
            },
        )
}

/// `a += b`, elementwise.
pub fn add_assign(a: &mut [f32], b: &[f32]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += *y;
    }
}

/// A thread pool with `threads` threads (benchmarks measure 1 and 2).
pub fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build().expect("creating a thread pool")
}
