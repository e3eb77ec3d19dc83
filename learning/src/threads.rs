//! Where a service's forward passes run. Candle's CPU matrix products split over the rayon pool
//! they are called from; called from a service's own thread they go to the process's global
//! pool, behind whatever else is queued there (an embedded simulator's camera rows), and a
//! batch-1 product gains little from two threads on a machine the workers already load. A
//! service loop run on a pool of its own keeps its products there.

/// Runs `f` on a rayon pool of `threads` threads of its own (named `name`), or, with 0, on the
/// calling thread with the process's global pool. The split of a product depends on candle's
/// thread count, not on the pool's, so the results are the same bits either way.
pub fn on_own_pool<R: Send>(threads: usize, name: &str, f: impl FnOnce() -> R + Send) -> R {
    if threads == 0 {
        return f();
    }
    let name = name.to_string();
    match rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(move |i| format!("{name}-{i}"))
        .build()
    {
        Ok(pool) => pool.install(f),
        Err(e) => {
            tracing::warn!("no pool of {threads} threads ({e}): the global pool serves");
            f()
        }
    }
}

/// The variable candle reads its pool's spin count from, and the count set unless the user set
/// one: enough to catch the next operation of the same forward pass, not to hold a core.
pub const SPIN_LIMIT_VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";
pub const SPIN_LIMIT: u32 = 100;

/// Settles the thread counts once, first thing in `main`, before the program has threads.
/// Candle sizes each matrix product by `RAYON_NUM_THREADS` and, when that is unset, counts the
/// physical cores anew from `/proc/cpuinfo` on every product (measured: 18,656 reads of it in a
/// short `openvln bench bus --part training`, none with the variable set). So, unless the user
/// set it, the variable is set to the count candle would have found (the same products, the
/// same bits, read once), and the process's global rayon pool keeps rayon's own default, the
/// logical CPUs. Programs started by this one inherit the variable (their rayon pools then have
/// that many threads).
///
/// Candle's elementwise operations on 64 Ki elements or more run on a pool of its own whose
/// threads spin 25,000 times (milliseconds) before they sleep after each one; on a machine whose
/// cores the simulator and the services share, that spinning takes the core from whoever would
/// run (measured: 15% fewer RL rollout steps/s in-process). Unless the user set
/// `CANDLE_BARRIER_POOL_SPIN_LIMIT`, it is set to [`SPIN_LIMIT`]. Scheduling only: the same bits.
pub fn settle_thread_counts() {
    if std::env::var_os(SPIN_LIMIT_VAR).is_none() {
        // SAFETY: as below, before any thread.
        unsafe { std::env::set_var(SPIN_LIMIT_VAR, SPIN_LIMIT.to_string()) };
    }
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let logical = std::thread::available_parallelism().map_or(1, |n| n.get());
    let n = candle_core::utils::get_num_threads();
    // SAFETY: `main` calls this before it starts any thread, so nothing reads the environment
    // concurrently.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", n.to_string()) };
    // Fails only if the global pool already exists, which is then as it is.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(logical)
        .build_global();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn work_runs_on_a_pool_of_the_given_size() {
        assert_eq!(on_own_pool(1, "t", rayon::current_num_threads), 1);
        assert_eq!(on_own_pool(3, "t", rayon::current_num_threads), 3);
        assert_eq!(
            on_own_pool(0, "t", rayon::current_num_threads),
            rayon::current_num_threads()
        );
        assert!(on_own_pool(1, "named", || std::thread::current()
            .name()
            .is_some_and(|n| n == "named-0")));
    }
}
