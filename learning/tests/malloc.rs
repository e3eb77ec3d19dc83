//! `settle_malloc` (in a process of its own: the threshold is the whole process's).

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[test]
fn a_large_block_is_mapped_and_unmapped_after_settling() {
    openvln_learning::malloc::settle_malloc();
    // SAFETY: mallinfo2 only reads malloc's statistics.
    let mapped = || unsafe { libc::mallinfo2() }.hblkhd;
    // With glibc's default, freeing a mapped 16 MiB block raises the threshold to 16 MiB, so the
    // 8 MiB block below would come from the heap, whose pages stay resident after its free.
    drop(std::hint::black_box(vec![1u8; 16 << 20]));
    let before = mapped();
    let block = std::hint::black_box(vec![1u8; 8 << 20]);
    let with_block = mapped();
    drop(block);
    assert!(
        with_block >= before + (8 << 20),
        "{before} -> {with_block} bytes mapped with an 8 MiB block"
    );
    assert_eq!(mapped(), before, "bytes mapped after its free");
}
