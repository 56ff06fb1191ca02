//! Memory of this process: heap bytes counted by [`CountingAllocator`] (exact, once a
//! benchmark has called [`start_counting`] in a binary that installs it), and resident memory
//! read from Linux's /proc. Where neither is available there is no reading and reports say so
//! instead of inventing one.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicIsize, Ordering};

static COUNTING: AtomicBool = AtomicBool::new(false);
// Signed: memory allocated before counting started may be freed while it runs.
static CURRENT: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicIsize = AtomicIsize::new(0);

/// The system allocator, able to count live heap bytes and their peak. Install it with
/// `#[global_allocator]`; it only forwards to the system allocator (one relaxed load per call)
/// until a benchmark that measures memory calls [`start_counting`]. Freed memory then counts
/// as freed even where the C allocator keeps it resident, so stage peaks are the stage's own.
pub struct CountingAllocator;

/// Starts counting heap bytes (from zero: what was allocated before is not seen). Only the
/// benchmark's memory measurements call it, so a viewer session pays no counting.
pub fn start_counting() {
    if !COUNTING.swap(true, Ordering::Relaxed) {
        CURRENT.store(0, Ordering::Relaxed);
        PEAK.store(1, Ordering::Relaxed);
    }
}

fn grew(by: usize) {
    if COUNTING.load(Ordering::Relaxed) {
        let now = CURRENT.fetch_add(by as isize, Ordering::Relaxed) + by as isize;
        PEAK.fetch_max(now, Ordering::Relaxed);
    }
}

fn shrank(by: usize) {
    if COUNTING.load(Ordering::Relaxed) {
        CURRENT.fetch_sub(by as isize, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to `System`; only counters are added.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        shrank(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                grew(new_size - layout.size());
            } else {
                shrank(layout.size() - new_size);
            }
        }
        p
    }
}

/// Whether heap bytes are being counted: [`CountingAllocator`] is the global allocator and
/// [`start_counting`] was called.
fn counted() -> bool {
    COUNTING.load(Ordering::Relaxed) && PEAK.load(Ordering::Relaxed) > 1
}

/// Live heap bytes since counting started; `None` unless they are counted.
pub fn heap_bytes() -> Option<u64> {
    counted().then(|| CURRENT.load(Ordering::Relaxed).max(0) as u64)
}

/// Peak live heap bytes since counting started or the last [`reset_heap_peak`]; `None`
/// unless they are counted.
pub fn heap_peak_bytes() -> Option<u64> {
    counted().then(|| PEAK.load(Ordering::Relaxed).max(0) as u64)
}

/// Starts a new heap peak from the live bytes now.
pub fn reset_heap_peak() {
    if counted() {
        PEAK.store(CURRENT.load(Ordering::Relaxed).max(2), Ordering::Relaxed);
    }
}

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
