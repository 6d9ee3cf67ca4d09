//! glibc's malloc told to keep freed memory for reuse: the training
//! binaries' explicit opt-in ([`keep_freed_memory`]).
//!
//! A paper-batch step allocates and frees a few hundred MB of buffers
//! (`[P, M, ·]` tensors, the fused kernel's outputs and gradients). glibc
//! serves a block above its mmap threshold (which grows to 32 MiB at the
//! most) with a fresh `mmap` and unmaps it when freed, and trims the heap's
//! free top back to the system, so every step faulted the same pages in
//! again (zeroed by the kernel): on 2 Zen 3 cores about 70 000 page faults
//! and 0.2 CPU-seconds of system time a step, with the caches and TLBs
//! disturbed besides (docs/training.md).

// `mallopt` is a C call.
#![allow(unsafe_code)]

/// Heap top kept before glibc trims it back to the system, bytes (2 GiB:
/// above a paper-batch step's peak, below `int`'s limit).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: i32 = i32::MAX;

/// Extra bytes the heap grows by each time it has to (64 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TOP_PAD: i32 = 64 << 20;

/// Makes glibc's malloc serve every block from its heaps (no `mmap` per
/// block) and keep freed memory there for the next allocation, for the
/// rest of the process. Returns whether the settings took: `false` off
/// glibc, where the system allocator is left as it is.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: `mallopt` only changes glibc malloc's parameters (under
        // its own lock, so any thread may call it at any time); every value
        // passed is in the range it accepts.
        unsafe {
            libc::mallopt(libc::M_MMAP_MAX, 0) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
                && libc::mallopt(libc::M_TOP_PAD, TOP_PAD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    false
}
