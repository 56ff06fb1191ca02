//! Peak resident memory of this process, read from Linux's /proc. Elsewhere there is no
//! reading and reports say so instead of inventing one.

/// Peak resident set size (VmHWM) in bytes since the process started or since the last
/// [`reset_peak`]; `None` where /proc is unavailable.
pub fn peak_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Current resident set size (VmRSS) in bytes; `None` where /proc is unavailable.
pub fn resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Resets the peak to the current resident size (Linux ≥ 4.0: writing 5 to clear_refs), so
/// the next [`peak_bytes`] is the peak of one stage. Returns whether it worked.
pub fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Bytes in GiB.
pub fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_grows_with_an_allocation_when_proc_is_there() {
        let Some(before) = peak_bytes() else {
            eprintln!("skipped: no /proc/self/status on this system");
            return;
        };
        let block = vec![1u8; 64 << 20];
        std::hint::black_box(&block);
        let after = peak_bytes().unwrap();
        assert!(after >= before);
        assert!(after >= 64 << 20, "{after}");
        assert!(resident_bytes().unwrap() > 0);
    }
}
