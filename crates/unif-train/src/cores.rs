//! Pinning the process to a few of the machine's logical CPUs, so that a
//! benchmark on a large machine measures what a machine of that many cores
//! gives (`unif-train-bench --cores N`): rayon's pool, burn's threads and
//! every thread started afterwards see only those CPUs.
//!
//! [`choose`] is the pure part (which CPUs, from a topology); [`pin`] reads
//! the topology from Linux's `/sys/devices/system/cpu` and applies it.

use std::path::PathBuf;

/// One logical CPU the process may run on, with the physical core it is
/// part of (`physical_package_id`, `core_id` in sysfs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogicalCpu {
    /// The CPU's number (`cpuN`, the affinity mask's bit).
    pub id: usize,
    /// Its socket.
    pub package: usize,
    /// Its physical core within the socket.
    pub core: usize,
}

/// How the chosen logical CPUs sit on physical cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spread {
    /// Each on its own physical core (N cores, none shared): what "N cores"
    /// of an idle machine gives.
    DistinctCores,
    /// As few physical cores as possible, each with all its logical CPUs
    /// (SMT siblings): what a virtual machine whose N vCPUs are one core's
    /// hyperthreads gives.
    SharedCores,
}

impl Spread {
    /// The words used in output.
    pub fn describe(self) -> &'static str {
        match self {
            Spread::DistinctCores => "each on its own physical core",
            Spread::SharedCores => "SMT siblings sharing physical cores",
        }
    }
}

/// Why the CPUs could not be chosen or pinned.
#[derive(Debug, thiserror::Error)]
pub enum CoresError {
    /// No CPU asked for.
    #[error("--cores 0: at least one CPU is needed")]
    Zero,
    /// More CPUs asked for than the rule can give.
    #[error(
        "--cores {asked}: this process may run on {available} logical CPUs on {cores} physical cores ({spread}: at most {most})"
    )]
    TooFew {
        /// CPUs asked for.
        asked: usize,
        /// Logical CPUs the process may run on.
        available: usize,
        /// Physical cores they belong to.
        cores: usize,
        /// The rule ([`Spread::describe`]).
        spread: &'static str,
        /// The most the rule can give.
        most: usize,
    },
    /// SMT siblings asked for on a machine whose cores have one CPU each.
    #[error(
        "--cores {asked} --smt: no physical core here has more than one logical CPU (no SMT, or the machine hides it), so there are no siblings to share"
    )]
    NoSiblings {
        /// CPUs asked for.
        asked: usize,
    },
    /// A sysfs topology file could not be read.
    #[error("{path}: {error}")]
    Topology {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// A sysfs topology file does not hold a number.
    #[error("{path}: '{text}' is not a number")]
    BadTopology {
        /// The file.
        path: PathBuf,
        /// What it holds.
        text: String,
    },
    /// SMT siblings asked for where sysfs gives no topology.
    #[error(
        "--cores {asked} --smt: this system gives no CPU topology (no /sys/devices/system/cpu/cpuN/topology), so siblings cannot be found"
    )]
    NoTopology {
        /// CPUs asked for.
        asked: usize,
    },
    /// The affinity system call failed.
    #[error("sched_getaffinity/sched_setaffinity: {0}")]
    Affinity(std::io::Error),
    /// Not Linux.
    #[error("--cores: pinning to CPUs is only written for Linux")]
    Unsupported,
}

/// `n` of `cpus` (the logical CPUs the process may use, in any order),
/// in CPU-number order within the rule `spread` sets:
///
/// - [`Spread::DistinctCores`]: the lowest-numbered CPU of each physical
///   core, cores in order of their lowest CPU, first `n`;
/// - [`Spread::SharedCores`]: whole cores (all their CPUs, lowest first),
///   cores in the same order, the last one cut short when `n` ends inside
///   it; the cores with the most siblings first, so that 2 CPUs land on one
///   core where any core has two.
pub fn choose(
    cpus: &[LogicalCpu],
    n: usize,
    spread: Spread,
) -> Result<Vec<LogicalCpu>, CoresError> {
    if n == 0 {
        return Err(CoresError::Zero);
    }
    let mut sorted = cpus.to_vec();
    sorted.sort_by_key(|c| c.id);
    sorted.dedup_by_key(|c| c.id);
    // Physical cores in order of their lowest CPU, each with its CPUs.
    let mut cores: Vec<Vec<LogicalCpu>> = Vec::new();
    for c in sorted.iter().copied() {
        match cores
            .iter_mut()
            .find(|k| (k[0].package, k[0].core) == (c.package, c.core))
        {
            Some(k) => k.push(c),
            None => cores.push(vec![c]),
        }
    }
    let too_few = |most: usize| CoresError::TooFew {
        asked: n,
        available: sorted.len(),
        cores: cores.len(),
        spread: spread.describe(),
        most,
    };
    match spread {
        Spread::DistinctCores => {
            if n > cores.len() {
                return Err(too_few(cores.len()));
            }
            Ok(cores.iter().take(n).map(|k| k[0]).collect())
        }
        Spread::SharedCores => {
            if n > sorted.len() {
                return Err(too_few(sorted.len()));
            }
            if n > 1 && cores.iter().all(|k| k.len() == 1) {
                return Err(CoresError::NoSiblings { asked: n });
            }
            // Stable: among cores with as many siblings, the lowest first.
            cores.sort_by_key(|k| std::cmp::Reverse(k.len()));
            Ok(cores.into_iter().flatten().take(n).collect())
        }
    }
}

/// Physical cores the chosen CPUs occupy, as `(package, core)` in order.
pub fn physical_cores(chosen: &[LogicalCpu]) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for c in chosen {
        if !out.contains(&(c.package, c.core)) {
            out.push((c.package, c.core));
        }
    }
    out
}

/// The logical CPUs a process may run on, with their topology.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Allowed {
    /// In CPU-number order.
    pub cpus: Vec<LogicalCpu>,
    /// Whether sysfs gave the topology. Some sandboxes (gVisor) have no
    /// `cpuN/topology`: then every CPU counts as its own physical core
    /// (package 0, core = its number), and output says so.
    pub topology_known: bool,
}

/// The logical CPUs this process may run on now, with their topology.
#[cfg(target_os = "linux")]
pub fn allowed() -> Result<Allowed, CoresError> {
    #[allow(unsafe_code)]
    // SAFETY: `set` is a plain bit set the call fills in; its size is passed.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(CoresError::Affinity(std::io::Error::last_os_error()));
        }
        set
    };
    #[allow(unsafe_code)]
    // SAFETY: every `id` is below CPU_SETSIZE, the set's size in bits.
    let ids: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
        .filter(|&id| unsafe { libc::CPU_ISSET(id, &set) })
        .collect();
    let dir = |id: usize| PathBuf::from(format!("/sys/devices/system/cpu/cpu{id}/topology"));
    let topology_known = ids.first().is_none_or(|&id| dir(id).exists());
    let read = |id: usize, name: &str| -> Result<usize, CoresError> {
        let path = dir(id).join(name);
        let text = std::fs::read_to_string(&path).map_err(|error| CoresError::Topology {
            path: path.clone(),
            error,
        })?;
        text.trim().parse().map_err(|_| CoresError::BadTopology {
            path,
            text: text.trim().to_owned(),
        })
    };
    let cpus = ids
        .into_iter()
        .map(|id| {
            Ok(if topology_known {
                LogicalCpu {
                    id,
                    package: read(id, "physical_package_id")?,
                    core: read(id, "core_id")?,
                }
            } else {
                LogicalCpu {
                    id,
                    package: 0,
                    core: id,
                }
            })
        })
        .collect::<Result<Vec<_>, CoresError>>()?;
    Ok(Allowed {
        cpus,
        topology_known,
    })
}

/// Not written for this system.
#[cfg(not(target_os = "linux"))]
pub fn allowed() -> Result<Allowed, CoresError> {
    Err(CoresError::Unsupported)
}

/// Restricts the calling thread, and every thread it starts afterwards, to
/// `n` logical CPUs chosen by [`choose`] from `from` (what [`allowed`]
/// gave); call it before any other thread (rayon's pool) starts. Returns
/// the CPUs. Without a known topology [`Spread::SharedCores`] is refused.
pub fn pin(from: &Allowed, n: usize, spread: Spread) -> Result<Vec<LogicalCpu>, CoresError> {
    if !from.topology_known && spread == Spread::SharedCores {
        return Err(CoresError::NoTopology { asked: n });
    }
    let chosen = choose(&from.cpus, n, spread)?;
    set_affinity(&chosen)?;
    Ok(chosen)
}

#[cfg(target_os = "linux")]
fn set_affinity(cpus: &[LogicalCpu]) -> Result<(), CoresError> {
    #[allow(unsafe_code)]
    // SAFETY: the set is zeroed, filled with CPU numbers below CPU_SETSIZE
    // (they came from sched_getaffinity), and passed with its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in cpus {
            libc::CPU_SET(c.id, &mut set);
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(CoresError::Affinity(std::io::Error::last_os_error()));
        }
    }
    Ok(())
}

#[cfg(not(target_os = "linux"))]
fn set_affinity(_: &[LogicalCpu]) -> Result<(), CoresError> {
    Err(CoresError::Unsupported)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `cores` physical cores with `smt` CPUs each, numbered the way Linux
    /// usually numbers them (first thread of every core, then the second):
    /// core k has CPUs k, k + cores, …
    fn machine(packages: usize, cores: usize, smt: usize) -> Vec<LogicalCpu> {
        let per_package = cores * smt;
        let mut out = Vec::new();
        for p in 0..packages {
            for t in 0..smt {
                for k in 0..cores {
                    out.push(LogicalCpu {
                        id: p * cores + t * packages * cores + k,
                        package: p,
                        core: k,
                    });
                }
            }
        }
        assert_eq!(out.len(), packages * per_package);
        out
    }

    fn ids(c: &[LogicalCpu]) -> Vec<usize> {
        c.iter().map(|c| c.id).collect()
    }

    #[test]
    fn distinct_cores_take_one_cpu_of_each_core() {
        // 8 cores × 2 threads: CPUs 0–7 first threads, 8–15 their siblings.
        let m = machine(1, 8, 2);
        let c = choose(&m, 2, Spread::DistinctCores).unwrap();
        assert_eq!(ids(&c), [0, 1]);
        assert_eq!(physical_cores(&c), [(0, 0), (0, 1)]);
        // The order the CPUs come in does not matter.
        let mut rev = m.clone();
        rev.reverse();
        assert_eq!(choose(&rev, 2, Spread::DistinctCores).unwrap(), c);
        // All 8 cores; a ninth would need a sibling.
        assert_eq!(choose(&m, 8, Spread::DistinctCores).unwrap().len(), 8);
        let e = choose(&m, 9, Spread::DistinctCores).unwrap_err();
        assert!(matches!(e, CoresError::TooFew { most: 8, .. }), "{e}");
    }

    #[test]
    fn shared_cores_fill_a_core_with_its_siblings_first() {
        let m = machine(1, 8, 2);
        let c = choose(&m, 2, Spread::SharedCores).unwrap();
        assert_eq!(ids(&c), [0, 8]);
        assert_eq!(physical_cores(&c), [(0, 0)]);
        let c = choose(&m, 3, Spread::SharedCores).unwrap();
        assert_eq!(ids(&c), [0, 8, 1]);
        assert_eq!(choose(&m, 16, Spread::SharedCores).unwrap().len(), 16);
        assert!(choose(&m, 17, Spread::SharedCores).is_err());
        // A core left with one CPU (its sibling not allowed) comes last.
        let partial: Vec<_> = m.iter().copied().filter(|c| c.id != 8).collect();
        assert_eq!(
            ids(&choose(&partial, 2, Spread::SharedCores).unwrap()),
            [1, 9]
        );
    }

    #[test]
    fn cores_are_told_apart_by_package_as_well() {
        // Two sockets, core ids 0–3 in each: (package, core) is the core.
        let m = machine(2, 4, 1);
        let c = choose(&m, 8, Spread::DistinctCores).unwrap();
        assert_eq!(physical_cores(&c).len(), 8);
        assert!(choose(&m, 9, Spread::DistinctCores).is_err());
    }

    #[test]
    fn bad_requests_are_refused_with_the_reason() {
        let no_smt = machine(1, 2, 1);
        assert!(matches!(
            choose(&no_smt, 0, Spread::DistinctCores),
            Err(CoresError::Zero)
        ));
        let e = choose(&no_smt, 2, Spread::SharedCores).unwrap_err();
        assert!(matches!(e, CoresError::NoSiblings { asked: 2 }), "{e}");
        // One CPU shares nothing, so it needs no sibling.
        assert_eq!(ids(&choose(&no_smt, 1, Spread::SharedCores).unwrap()), [0]);
        let e = choose(&no_smt, 3, Spread::DistinctCores).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("--cores 3") && text.contains("2 logical CPUs on 2 physical cores"),
            "{text}"
        );
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn pinning_restricts_the_thread_and_the_threads_it_starts() {
        // On a thread of its own: the affinity is the calling thread's.
        std::thread::spawn(|| {
            let before = allowed().unwrap();
            let chosen = pin(&before, 1, Spread::DistinctCores).unwrap();
            assert_eq!(chosen.len(), 1);
            assert!(before.cpus.contains(&chosen[0]));
            assert_eq!(allowed().unwrap().cpus, chosen);
            assert_eq!(std::thread::available_parallelism().unwrap().get(), 1);
            let child = std::thread::spawn(|| allowed().unwrap().cpus)
                .join()
                .unwrap();
            assert_eq!(child, chosen, "a thread started after pinning inherits it");
        })
        .join()
        .unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn this_machines_cpus_are_read() {
        // The process may run on at least one CPU; available_parallelism
        // is the affinity's count or less (a cgroup quota).
        let a = allowed().unwrap();
        assert!(!a.cpus.is_empty());
        let n = std::thread::available_parallelism().unwrap().get();
        assert!(
            a.cpus.len() >= n,
            "{} CPUs allowed, {n} available",
            a.cpus.len()
        );
        assert!(a.cpus.windows(2).all(|w| w[0].id < w[1].id));
        // Without a topology SMT siblings are refused, not guessed.
        let blind = Allowed {
            cpus: a.cpus.clone(),
            topology_known: false,
        };
        assert!(matches!(
            pin(&blind, 2, Spread::SharedCores),
            Err(CoresError::NoTopology { asked: 2 })
        ));
    }
}
