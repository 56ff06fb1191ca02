//! Cache hints for attribute rows read in an order the hardware cannot predict (graph
//! neighbours of a search or a kNN descent): asked for ahead, their loads overlap.

/// Hints the CPU to fetch the cache lines that hold `data[at..at + len]` (clamped to
/// `data`). It changes no result. (Elements of 1, 2, 4 or 8 bytes never straddle a line.)
#[inline(always)]
pub(crate) fn prefetch<T>(data: &[T], at: usize, len: usize) {
    let end = at.saturating_add(len).min(data.len());
    if at < end {
        let span = &data[at..end];
        prefetch_raw(span.as_ptr().cast::<u8>(), std::mem::size_of_val(span));
    }
}

/// [`prefetch`] of the `bytes` bytes from `at`, through a raw pointer: for memory that another
/// thread may be writing, where no reference to it may be made. It reads nothing.
#[inline(always)]
pub(crate) fn prefetch_raw(at: *const u8, bytes: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        const LINE: usize = 64;
        let mut line = at.wrapping_sub(at as usize % LINE);
        let last = at.wrapping_add(bytes.saturating_sub(1));
        while bytes > 0 && line <= last {
            // SAFETY: a prefetch never faults, reads no value into the program, and writes
            // nothing; an address outside the allocation is only a wasted hint.
            unsafe { _mm_prefetch(line.cast::<i8>(), _MM_HINT_T0) };
            line = line.wrapping_add(LINE);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (at, bytes);
}

#[cfg(test)]
mod tests {
    use super::prefetch;

    #[test]
    fn prefetch_accepts_any_span_without_effect() {
        let data: Vec<f32> = (0..100).map(|i| i as f32).collect();
        let before = data.clone();
        for (at, len) in [
            (0, 0),
            (0, 100),
            (99, 1),
            (99, 50),
            (100, 1),
            (7, usize::MAX),
        ] {
            prefetch(&data, at, len);
        }
        prefetch::<u32>(&[], 0, 4);
        prefetch(&[1usize, 2, 3], 1, 2);
        assert_eq!(data, before);
    }
}
