//! Large parameter tables: zeroed allocations that ask Linux for transparent huge pages
//! (`madvise(MADV_HUGEPAGE)`), which cuts TLB misses of random table lookups roughly in
//! half on this machine class. Elsewhere (or when the kernel says no) it is a plain Vec.

/// Size above which huge pages are requested.
const HUGE_THRESHOLD_BYTES: usize = 4 << 20;

/// A zeroed `Vec<f32>` of length `n`, with huge pages requested when it is large.
pub fn zeroed_vec(n: usize) -> Vec<f32> {
    let v = vec![0.0f32; n];
    advise_huge(&v);
    v
}

/// Requests huge pages for the 2 MiB-aligned interior of a slice (best effort).
pub fn advise_huge(v: &[f32]) {
    let bytes = std::mem::size_of_val(v);
    if bytes < HUGE_THRESHOLD_BYTES {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = v.as_ptr() as usize;
        let aligned = start.div_ceil(HUGE) * HUGE;
        let end = (start + bytes) / HUGE * HUGE;
        if end > aligned {
            // SAFETY: the range lies inside the live allocation of `v`; madvise only changes
            // how the kernel backs those pages, not their contents.
            unsafe {
                libc::madvise(aligned as *mut libc::c_void, end - aligned, libc::MADV_HUGEPAGE);
            }
        }
    }
}
