//! What every benchmark of the workspace prints beside its figures: the
//! machine it ran on ([`machine`]: CPU model with family and model
//! numbers, core clock, load average, memory, this process's resident
//! memory and CPU time; Linux `/proc`, unknown elsewhere) and the
//! statistics timings are reported with ([`stats`]: min and median of a
//! run's steps). And [`runtime_dir`]: the private `XDG_RUNTIME_DIR` every
//! binary that opens a Vulkan instance sets on a headless Linux machine.
//! No dependencies, so the meshing crates and training share it.

pub mod machine;
pub mod runtime_dir;
pub mod stats;

pub use machine::{
    available_memory, core_clock_ghz, cpu_model, cpu_model_of, load_average, load_average_text,
    peak_rss_mib, process_cpu_seconds, reset_peak_rss, rss_mib, summary,
};
pub use stats::{median, min, min_median};
