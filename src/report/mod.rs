//! Benchmark reports: repeated measurements summarised, tables written as Markdown and CSV,
//! charts drawn with plotters, growth exponents fitted, and peak memory read from the OS.
//! Plain Rust, no Bevy: `hsne-volume bench` fills these with measurements.

pub mod chart;
pub mod fit;
pub mod memory;
pub mod table;

pub use fit::{power_law, PowerLaw};
pub use table::Table;

/// Median, minimum and maximum of repeated measurements.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Median (the mean of the two middle values for an even count).
    pub median: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// How many values.
    pub runs: usize,
}

impl Summary {
    /// Summarises `values`; `None` when there are none or one is not finite.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Self {
            median,
            min: v[0],
            max: v[n - 1],
            runs: n,
        })
    }

    /// "median (min–max, n runs)" with `unit` and the given decimals.
    pub fn describe(&self, decimals: usize, unit: &str) -> String {
        if self.runs == 1 {
            return format!("{:.*}{unit} (1 run)", decimals, self.median);
        }
        format!(
            "{:.*}{unit} ({:.*}–{:.*}, {} runs)",
            decimals, self.median, decimals, self.min, decimals, self.max, self.runs
        )
    }
}

/// Indices of the points on the Pareto front of (cost, quality): no other point is at least
/// as cheap and at least as good while strictly better in one. Sorted by cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && !points[i].1.is_nan())
        .collect();
    order.sort_by(|&a, &b| {
        points[a]
            .0
            .total_cmp(&points[b].0)
            .then(points[b].1.total_cmp(&points[a].1))
    });
    let mut front = Vec::new();
    let mut best = f64::NEG_INFINITY;
    for i in order {
        if points[i].1 > best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_odd_and_even_counts() {
        let s = Summary::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.median, s.min, s.max, s.runs), (2.0, 1.0, 3.0, 3));
        assert_eq!(Summary::of(&[4.0, 1.0, 2.0, 3.0]).unwrap().median, 2.5);
        assert!(Summary::of(&[]).is_none());
        assert!(Summary::of(&[1.0, f64::NAN]).is_none());
        assert_eq!(
            Summary::of(&[0.5]).unwrap().describe(2, " s"),
            "0.50 s (1 run)"
        );
    }

    #[test]
    fn pareto_front_keeps_only_undominated_points() {
        // (time, PSNR): b is dominated by a (slower and worse), d ties a's time but is worse.
        let pts = [
            (1.0, 30.0),
            (2.0, 25.0),
            (3.0, 50.0),
            (1.0, 20.0),
            (0.5, 10.0),
        ];
        assert_eq!(pareto_front(&pts), vec![4, 0, 2]);
        // An infinite PSNR (identical to the reference) is the best quality there is.
        assert_eq!(
            pareto_front(&[(5.0, f64::INFINITY), (1.0, 40.0)]),
            vec![1, 0]
        );
        assert!(pareto_front(&[]).is_empty());
    }
}
