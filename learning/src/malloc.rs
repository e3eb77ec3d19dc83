//! Where a process's large blocks come from. glibc's malloc maps a block above its mmap threshold
//! with `mmap` and unmaps it on `free`, but by default it raises the threshold to the size of each
//! such block freed (up to 32 MiB), after which candle's tensors of a training update are carved
//! from the heap between long-lived small blocks, and the heap's pages stay resident. Measured
//! through the services (issue 14; the README's endurance part has the runs), the trainer's
//! resident memory at the same point of each iteration grew by 0.8-1.4 MiB an iteration with the
//! default and by 0.2-0.6 MiB with the threshold fixed, holding a third of the memory, for an
//! update about 20% slower (every large tensor a fresh mapping whose pages fault in). Most of
//! what was left was a leak (Adam's moments holding every earlier step's graph, fixed in
//! `openvln_nn::optim`); with it fixed, the adaptive threshold has not been measured again.

/// The fixed mmap threshold, bytes: glibc's own default before it adapts.
pub const MMAP_THRESHOLD: i32 = 128 * 1024;

/// Fixes glibc's mmap threshold at [`MMAP_THRESHOLD`], first thing in `main`, unless the user
/// chose one (`MALLOC_MMAP_THRESHOLD_` or `glibc.malloc.mmap_threshold` in `GLIBC_TUNABLES`,
/// which glibc has read already). Elsewhere than glibc it does nothing.
pub fn settle_malloc() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let tunables = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
        if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none()
            && !tunables.contains("glibc.malloc.mmap_threshold")
        {
            // SAFETY: mallopt only changes malloc's parameters, under malloc's own lock.
            unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) };
        }
    }
}
