//! `settle_thread_counts` (in a process of its own: it sets an environment variable): candle's
//! count is written down once, rayon's global pool keeps the logical CPUs, candle's pool spins
//! briefly.

#[test]
fn candle_reads_its_count_from_the_environment_and_rayon_keeps_its_default() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        eprintln!("skipped: RAYON_NUM_THREADS is set, so there is nothing to settle");
        return;
    }
    let candle = candle_core::utils::get_num_threads();
    let spin = std::env::var_os(openvln_learning::threads::SPIN_LIMIT_VAR);
    openvln_learning::threads::settle_thread_counts();
    assert_eq!(
        std::env::var("RAYON_NUM_THREADS").unwrap(),
        candle.to_string()
    );
    assert_eq!(candle_core::utils::get_num_threads(), candle);
    if spin.is_none() {
        assert_eq!(
            std::env::var(openvln_learning::threads::SPIN_LIMIT_VAR).unwrap(),
            openvln_learning::threads::SPIN_LIMIT.to_string()
        );
    }
    assert_eq!(
        rayon::current_num_threads(),
        std::thread::available_parallelism().unwrap().get()
    );
}
