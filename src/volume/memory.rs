//! Refusing allocations the machine cannot satisfy, before making them.

use super::VolumeError;

/// Bytes of memory the OS says are available now (Linux `MemAvailable`); `None` elsewhere.
pub fn available_memory_bytes() -> Option<u64> {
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
