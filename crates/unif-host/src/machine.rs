//! The machine a figure was measured on, from Linux `/proc` (NaN, None or
//! "unknown" elsewhere): timings compare only between runs on the same
//! CPU at the same clock and load.

/// Peak resident set size of this process in MiB (`VmHWM`; NaN where
/// `/proc` is unavailable).
pub fn peak_rss_mib() -> f64 {
    status_mib("VmHWM:")
}

/// Resident set size of this process now, MiB (`VmRSS`; NaN where `/proc`
/// is unavailable): what a later [`peak_rss_mib`] after
/// [`reset_peak_rss`] starts from.
pub fn rss_mib() -> f64 {
    status_mib("VmRSS:")
}

/// A `kB` field of `/proc/self/status`, in MiB.
fn status_mib(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with(field)).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// Resets the peak resident set size (`VmHWM`) to the current one, so that
/// [`peak_rss_mib`] measures what follows (Linux `clear_refs`; false where
/// that is unavailable).
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The CPU's model name (`/proc/cpuinfo`) with its family and model
/// numbers, and its logical CPU count.
pub fn cpu_model() -> (String, usize) {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    (cpu_model_of(&info), cpus)
}

/// The first processor's model name in `/proc/cpuinfo` text, then `(family
/// F, model M)` where both are given: virtual machines often name only
/// the brand ("AMD EPYC"), and the numbers tell a Zen 3 (family 25 model
/// 1) from a Zen 5 (family 26).
pub fn cpu_model_of(info: &str) -> String {
    let first = info.split("\n\n").next().unwrap_or("");
    let field = |key: &str| {
        first
            .lines()
            .filter_map(|l| l.split_once(':'))
            .find(|(k, _)| k.trim() == key)
            .map(|(_, v)| v.trim().to_owned())
    };
    let name =
        field("model name").unwrap_or_else(|| "unknown (no /proc/cpuinfo model name)".into());
    match (field("cpu family"), field("model")) {
        (Some(f), Some(m)) => format!("{name} (family {f}, model {m})"),
        _ => name,
    }
}

/// `n` (a multiple of 4, at least 4) integer additions, each depending on
/// the one before: one a cycle on x86-64 cores.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn dependent_adds(n: u64) {
    let (mut x, mut left) = (0u64, n.max(4) / 4 * 4);
    // SAFETY: register arithmetic and a backward branch only; `left` is a
    // positive multiple of 4, so the loop ends at zero.
    unsafe {
        std::arch::asm!(
            "2:",
            "add {x}, 1",
            "add {x}, 1",
            "add {x}, 1",
            "add {x}, 1",
            "sub {n}, 4",
            "jnz 2b",
            x = inout(reg) x,
            n = inout(reg) left,
            options(nomem, nostack),
        );
    }
    std::hint::black_box((x, left));
}

/// The clock this thread's core runs at now, GHz, from the time a chain of
/// dependent integer additions takes (the best of a few runs over about
/// `seconds` in all): figures of different runs and hosts compare only at
/// the same clock, and a shared host's clock changes during a session.
/// `None` off x86-64.
pub fn core_clock_ghz(seconds: f64) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let runs = 5;
        let mut n: u64 = 1 << 22;
        let mut best = 0.0f64;
        // Grow the chain until one run takes its share of `seconds`.
        loop {
            let t0 = std::time::Instant::now();
            dependent_adds(n);
            let s = t0.elapsed().as_secs_f64();
            if s >= seconds / runs as f64 || n >= 1 << 40 {
                best = best.max(n as f64 / s);
                break;
            }
            n *= 2;
        }
        for _ in 1..runs {
            let t0 = std::time::Instant::now();
            dependent_adds(n);
            best = best.max(n as f64 / t0.elapsed().as_secs_f64());
        }
        Some(best * 1e-9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = seconds;
        None
    }
}

/// Available memory (`MemAvailable` of `/proc/meminfo`), bytes; None
/// where unknown.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The 1-, 5- and 15-minute load averages (`/proc/loadavg`).
pub fn load_average() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// [`load_average`] for a report line: `a / b / c (1 / 5 / 15 min)`, or
/// `unknown (no /proc/loadavg)`.
pub fn load_average_text() -> String {
    match load_average() {
        Some([a, b, c]) => format!("{a:.2} / {b:.2} / {c:.2} (1 / 5 / 15 min)"),
        None => "unknown (no /proc/loadavg)".into(),
    }
}

/// User + system CPU seconds of this process, all threads (`/proc/self/stat`
/// in USER_HZ = 100 ticks a second; NaN where unavailable).
pub fn process_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // Fields after the parenthesised command name; utime, stime are 14, 15.
            let rest = &s[s.rfind(')')? + 1..];
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(f64::NAN)
}

/// One line for a benchmark's header: `cpu <model>, <n> logical CPUs; load
/// average a / b / c; core clock x.xx GHz` (each part "unknown" where it
/// cannot be read; the clock measured over about 0.2 s).
pub fn summary() -> String {
    let (model, cpus) = cpu_model();
    let load = load_average_text();
    let clock = core_clock_ghz(0.2).map_or("unknown".into(), |g| format!("{g:.2} GHz"));
    format!("cpu {model}, {cpus} logical CPUs; load average {load}; core clock {clock}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model is named with its family and model numbers (read from
    /// the first processor only), since a virtual machine's model name is
    /// often the brand alone.
    #[test]
    fn the_cpu_model_names_its_family_and_model() {
        let info = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n\
                    model name\t: AMD EPYC\n\nprocessor\t: 1\ncpu family\t: 25\nmodel\t\t: 1\n\
                    model name\t: Other\n";
        assert_eq!(cpu_model_of(info), "AMD EPYC (family 26, model 2)");
        assert_eq!(cpu_model_of("model name\t: Some CPU\n"), "Some CPU");
        assert!(
            cpu_model_of("").starts_with("unknown"),
            "{}",
            cpu_model_of("")
        );
    }

    /// The header line has every part, and on Linux x86-64 real figures:
    /// a model, a load average and a clock between 0.3 and 8 GHz.
    #[test]
    fn the_summary_names_the_machine() {
        let s = summary();
        assert!(s.starts_with("cpu "), "{s}");
        assert!(s.contains("logical CPUs; load average "), "{s}");
        if cfg!(all(target_os = "linux", target_arch = "x86_64")) {
            assert!(!s.contains("unknown"), "{s}");
            let ghz: f64 = s
                .rsplit("core clock ")
                .next()
                .and_then(|t| t.strip_suffix(" GHz"))
                .and_then(|t| t.parse().ok())
                .unwrap_or_else(|| panic!("no clock in {s}"));
            assert!((0.3..8.0).contains(&ghz), "{s}");
        }
    }

    /// Resident memory grows when a buffer is touched, and the peak since
    /// the reset holds it.
    #[test]
    fn resident_memory_sees_a_touched_buffer() {
        if !cfg!(target_os = "linux") {
            return;
        }
        assert!(reset_peak_rss());
        let before = rss_mib();
        let v = vec![1u8; 64 << 20];
        std::hint::black_box(&v);
        let peak = peak_rss_mib();
        assert!(
            peak >= before + 60.0,
            "peak {peak} MiB, before {before} MiB"
        );
        drop(v);
    }
}
