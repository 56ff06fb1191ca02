//! Timing, formatting and the phantom: the helpers every section of the benchmark shares.

use crate::render::Frame;
use crate::report::{memory, Summary};
use crate::volume::phantom::{generate, PhantomParams};
use crate::volume::{Normalisation, Volume};
use anyhow::{Context, Result};
use std::time::Instant;

pub(super) fn phantom(dims: [usize; 3], channels: usize, seed: u64) -> Result<Volume> {
    let mut v = generate(&PhantomParams {
        dims,
        channels,
        seed,
    })
    .context("generating the phantom")?;
    v.normalise(Normalisation::MinMax);
    Ok(v)
}

/// Runs `f` up to `runs` times (once if the first run is slower than `repeat_below`), and
/// summarises the seconds it reports; returns the last result too.
pub(super) fn repeat<T>(
    runs: usize,
    repeat_below: f64,
    mut f: impl FnMut() -> Result<(f64, T)>,
) -> Result<(Summary, T)> {
    let mut seconds = Vec::new();
    let mut last = None;
    for r in 0..runs.max(1) {
        let (s, t) = f()?;
        seconds.push(s);
        last = Some(t);
        if r == 0 && s > repeat_below {
            break;
        }
    }
    let summary = Summary::of(&seconds).context("a measurement was not finite")?;
    Ok((summary, last.expect("at least one run")))
}

/// The frame time of `f` by [`repeat`], and the samples of its last frame and the threads
/// that rendered it.
pub(super) fn time_frame(
    runs: usize,
    repeat_below: f64,
    f: &dyn Fn() -> Result<Frame>,
) -> Result<(Summary, u64, usize)> {
    let (s, (samples, threads)) = repeat(runs, repeat_below, || {
        let frame = f()?;
        Ok((
            frame.stats.wall_seconds,
            (frame.stats.samples, frame.stats.threads),
        ))
    })?;
    Ok((s, samples, threads))
}

pub(super) fn timed<T>(f: impl FnOnce() -> Result<T>) -> Result<(f64, T)> {
    let clock = Instant::now();
    let t = f()?;
    Ok((clock.elapsed().as_secs_f64(), t))
}

pub(super) fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<u64>().ok())
        })
        .map_or("unknown memory".into(), |kib| {
            format!("{:.0} GiB", memory::gib(kib * 1024))
        });
    format!(
        "{cpu}, {cores} logical cores available, {mem}, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock.
pub(super) fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    // Howard Hinnant's civil-from-days.
    let z = secs.div_euclid(86_400) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

pub(super) fn gib(b: Option<u64>) -> String {
    b.map_or("n/a".into(), |b| format!("{:.2}", memory::gib(b)))
}

pub(super) fn secs(s: f64) -> String {
    if s >= 100.0 {
        format!("{s:.0}")
    } else if s >= 1.0 {
        format!("{s:.2}")
    } else {
        format!("{s:.4}")
    }
}

pub(super) fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or("—".into(), f)
}

pub(super) fn db(p: f64) -> String {
    if p.is_infinite() {
        "∞ (identical)".into()
    } else {
        format!("{p:.1}")
    }
}

pub(super) fn scale_name(scale: usize) -> String {
    if scale == 0 {
        "flat t-SNE".into()
    } else {
        format!("level {scale}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn today_is_a_plausible_date() {
        let d = today();
        assert_eq!(d.len(), 10);
        assert!(d.as_str() >= "2024-01-01", "{d}");
    }

    #[test]
    fn repeat_stops_after_a_slow_first_run() {
        let mut calls = 0;
        let (s, _) = repeat(5, 1.0, || {
            calls += 1;
            Ok((2.0, ()))
        })
        .unwrap();
        assert_eq!((calls, s.runs), (1, 1));
        let (s, _) = repeat(3, 1.0, || Ok((0.5, ()))).unwrap();
        assert_eq!(s.runs, 3);
    }
}
