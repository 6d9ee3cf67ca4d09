//! Process settings for fast CPU training: subnormal floats flushed to zero
//! (Softplus(100), sigmoid(100x) and the perimeter term's exp produce
//! subnormals that hit the x86 slow path) on every rayon worker and on the
//! calling thread.

/// Sets FTZ and DAZ in this thread's MXCSR (x86-64 only; a no-op elsewhere).
pub fn flush_subnormals_on_this_thread() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: writing MXCSR only changes this thread's floating-point
    // rounding/denormal flags; FTZ (bit 15) and DAZ (bit 6) are valid on every
    // x86-64 CPU with SSE2.
    unsafe {
        let mut csr: u32 = 0;
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
        csr |= (1 << 15) | (1 << 6);
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack));
    }
}

/// Builds the global rayon pool with subnormal flushing on each worker (once
/// per process; later calls keep the first pool) and flushes on this thread.
pub fn init_cpu_runtime() {
    let _ = rayon::ThreadPoolBuilder::new()
        .start_handler(|_| flush_subnormals_on_this_thread())
        .build_global();
    flush_subnormals_on_this_thread();
}
