//! Subnormal floats flushed to zero (FTZ/DAZ) for fast CPU training, as an
//! explicit, scoped opt-in: Softplus(100), sigmoid(100x) and the perimeter
//! term's exp produce subnormals that hit the x86 slow path. Nothing here
//! runs unless a binary asks for it, and every change to a thread's MXCSR is
//! undone when its scope ends, so evaluation and meshing (whose parity tests
//! run without FTZ) never inherit it.

/// FTZ (bit 15) and DAZ (bit 6) of MXCSR.
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn read_mxcsr() -> u32 {
    let mut csr: u32 = 0;
    // SAFETY: `stmxcsr` only stores this thread's MXCSR into `csr`, a valid,
    // aligned u32 on our stack; every x86-64 CPU has SSE.
    unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack)) };
    csr
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn write_mxcsr(csr: u32) {
    // SAFETY: `ldmxcsr` only changes this thread's floating-point control
    // flags; the value is one read from MXCSR with at most FTZ/DAZ changed,
    // so no reserved bit is set.
    unsafe { std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack)) };
}

/// FTZ and DAZ on the current thread until dropped, which restores the
/// thread's previous MXCSR (x86-64; a no-op elsewhere).
#[must_use = "the flags are restored when the guard is dropped"]
pub struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    /// Sets FTZ and DAZ on this thread.
    pub fn on_this_thread() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = read_mxcsr();
            write_mxcsr(saved | FTZ_DAZ);
            Self { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self {}
    }

    /// Whether FTZ and DAZ are set on this thread now.
    pub fn active_on_this_thread() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            read_mxcsr() & FTZ_DAZ == FTZ_DAZ
        }
        #[cfg(not(target_arch = "x86_64"))]
        false
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr(self.saved);
    }
}

/// Runs `f` with FTZ/DAZ on this thread and on every worker of a rayon pool
/// made for it (so parallel work inside `f` flushes too); the pool's threads
/// end with it and this thread's flags are restored afterwards. The training
/// binaries wrap their training in this; libraries never call it.
pub fn with_flushed_subnormals<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("unif-train-{i}"))
        // Each worker keeps its guard for its whole life: the pool is this
        // scope's, so the flags end with the threads.
        .start_handler(|_| std::mem::forget(FlushSubnormals::on_this_thread()))
        .build();
    let _here = FlushSubnormals::on_this_thread();
    match pool {
        Ok(pool) => pool.install(f),
        // Without a pool of our own (threads exhausted), the global one
        // runs `f` without flushing on its workers: slower, same results.
        Err(_) => f(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_are_scoped() {
        let before = FlushSubnormals::active_on_this_thread();
        {
            let _g = FlushSubnormals::on_this_thread();
            #[cfg(target_arch = "x86_64")]
            {
                assert!(FlushSubnormals::active_on_this_thread());
                // A subnormal input reads as zero under DAZ.
                let tiny = std::hint::black_box(f32::from_bits(1));
                assert_eq!(std::hint::black_box(tiny * 1.0), 0.0);
            }
        }
        assert_eq!(FlushSubnormals::active_on_this_thread(), before);
        #[cfg(target_arch = "x86_64")]
        {
            let (on_worker, after) = with_flushed_subnormals(|| {
                let w = rayon::join(FlushSubnormals::active_on_this_thread, || ()).0;
                (w, FlushSubnormals::active_on_this_thread())
            });
            assert!(
                on_worker && after,
                "the pool and the caller flush inside the scope"
            );
            assert_eq!(FlushSubnormals::active_on_this_thread(), before);
            // Outside, a subnormal survives arithmetic.
            let tiny = std::hint::black_box(f32::from_bits(1));
            assert_ne!(std::hint::black_box(tiny * 1.0), 0.0);
        }
    }
}
