//! Refusing allocations the machine cannot satisfy, before making them.

use super::VolumeError;

/// Bytes of memory the OS says are available now: Linux's `MemAvailable`, or less where the
/// process's control group (a container, a batch job) has a lower limit left; `None` where
/// neither can be read.
pub fn available_memory_bytes() -> Option<u64> {
    match (meminfo_available(), cgroup_headroom()) {
        (Some(a), Some(c)) => Some(a.min(c)),
        (a, c) => a.or(c),
    }
}

/// What this process's control group still allows: its limit less its usage, counting the
/// page cache it holds as free (the kernel reclaims it before killing anything). Reads cgroup
/// v2 (`memory.max`) or v1 (`memory.limit_in_bytes`); `None` where no limit is set.
fn cgroup_headroom() -> Option<u64> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let v2 = own.lines().find_map(|l| l.strip_prefix("0::"));
    let candidates = [
        v2.map(|p| {
            (
                format!("/sys/fs/cgroup{}", p.trim()),
                "memory.max",
                "memory.current",
                "file",
            )
        }),
        Some((
            "/sys/fs/cgroup/memory".to_string(),
            "memory.limit_in_bytes",
            "memory.usage_in_bytes",
            "total_cache",
        )),
    ];
    candidates
        .into_iter()
        .flatten()
        .find_map(|(dir, max, used, cache)| {
            let number = |name: &str| {
                std::fs::read_to_string(format!("{dir}/{name}"))
                    .ok()?
                    .trim()
                    .parse::<u64>()
                    .ok()
            };
            // "max", or v1's "no limit" (about 2^63), mean unlimited.
            let max = number(max).filter(|&m| m < 1 << 60)?;
            let used = number(used)?;
            let cached = std::fs::read_to_string(format!("{dir}/memory.stat"))
                .ok()
                .and_then(|stat| {
                    stat.lines().find_map(|l| {
                        l.strip_prefix(cache)?
                            .strip_prefix(' ')?
                            .trim()
                            .parse()
                            .ok()
                    })
                })
                .unwrap_or(0u64);
            Some(max.saturating_sub(used.saturating_sub(cached)))
        })
}

fn meminfo_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("MemAvailable:"))
        .and_then(|rest| {
            rest.trim()
                .trim_end_matches("kB")
                .trim()
                .parse::<u64>()
                .ok()
        })
        .map(|kib| kib * 1024)
}

/// Errors when `bytes` (None = overflowed u128 arithmetic) exceeds the available memory.
pub fn check_allocation(what: &str, bytes: Option<u128>) -> Result<(), VolumeError> {
    let available = available_memory_bytes()
        .map(u128::from)
        .unwrap_or(u128::MAX);
    // Also refuse what a 64-bit address space cannot index at all.
    let limit = available.min(isize::MAX as u128);
    match bytes {
        Some(b) if b <= limit => Ok(()),
        _ => Err(VolumeError::TooLarge {
            what: what.to_string(),
            needed: bytes.map_or_else(|| "more than 2^128 bytes".to_string(), format_bytes),
            available: format_bytes(available.min(u64::MAX as u128)),
        }),
    }
}

/// Formats a byte count as B / KiB / MiB / GiB / TiB / PiB / EiB.
pub fn format_bytes(bytes: u128) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[unit])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_more_than_available_and_overflow() {
        assert!(check_allocation("x", Some(16)).is_ok());
        let err = check_allocation("a 4D grid", Some(u128::MAX / 2)).unwrap_err();
        assert!(err.to_string().contains("a 4D grid would need"), "{err}");
        assert!(check_allocation("x", None).is_err());
    }

    #[test]
    fn formats_units() {
        assert_eq!(format_bytes(12), "12 B");
        assert_eq!(format_bytes(3 * 1024 * 1024), "3.0 MiB");
    }
}
