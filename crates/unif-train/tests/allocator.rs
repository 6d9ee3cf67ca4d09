//! `allocator::keep_freed_memory` in a process of its own: a freed 48 MiB
//! block (above glibc's largest mmap threshold, 32 MiB) is page-faulted in
//! again on reuse before the call, and not after it.

// Test code may unwrap (the workspace lint is for library and binary code).
#![allow(clippy::unwrap_used)]

/// Minor page faults of this process so far (`/proc/self/stat` field 10).
fn minor_faults() -> u64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    // Fields after the command name, which is in parentheses.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    rest.split(' ').nth(7).unwrap().parse().unwrap()
}

/// Page faults of allocating, touching and freeing `bytes` once.
fn faults_of_one_block(bytes: usize) -> u64 {
    let before = minor_faults();
    let mut v = vec![0u8; bytes];
    for i in (0..bytes).step_by(4096) {
        v[i] = 1;
    }
    std::hint::black_box(&v);
    drop(v);
    minor_faults() - before
}

#[test]
fn freed_memory_is_reused_without_page_faults() {
    if !cfg!(all(target_os = "linux", target_env = "gnu")) {
        println!("NOT RUN: glibc only (the setting is a no-op elsewhere)");
        assert!(!unif_train::allocator::keep_freed_memory());
        return;
    }
    let bytes = 48 << 20;
    let pages = (bytes / 4096) as u64;
    faults_of_one_block(bytes);
    let plain = faults_of_one_block(bytes);
    assert!(unif_train::allocator::keep_freed_memory());
    faults_of_one_block(bytes);
    let kept = faults_of_one_block(bytes);
    println!("page faults reusing a freed 48 MiB block: {plain} before, {kept} after");
    assert!(
        plain > pages / 2,
        "glibc reused the block already: {plain} faults"
    );
    assert!(
        kept < pages / 20,
        "{kept} faults of {pages} pages after the call"
    );
}
