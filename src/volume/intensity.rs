//! Intensity transforms for marker data, per channel over the N×D voxel-major attribute
//! block: percentile clipping (hot pixels and saturated spots would otherwise squeeze every
//! other value of a channel into a sliver of [0, 1]) and the arcsinh transform of cytometry.
//!
//! The command line applies them in the order load → [`Volume::clip_percentiles`] →
//! normalisation ([`Volume::asinh`] is followed there by a min–max to [0, 1]).
//!
//! **Percentiles** are exact and deterministic: the order statistics are found by
//! `select_nth_unstable` on a copy of the channel (the k-th smallest value is one number,
//! whatever order the selection leaves the rest in), and between two ranks the value is interpolated
//! linearly — the "linear" rule of NumPy's `percentile` (Hyndman & Fan's type 7): with the
//! channel's n values sorted as x₀ ≤ … ≤ xₙ₋₁, percentile p ∈ [0, 100] lies at rank
//! h = (n − 1)·p / 100 and is x⌊h⌋ + (h − ⌊h⌋)·(x⌊h⌋₊₁ − x⌊h⌋), computed in f64 and never
//! outside [x⌊h⌋, x⌊h⌋₊₁]. Percentile 0 is the minimum and 100 the maximum, so clipping at
//! 0,100 changes nothing.

use super::Volume;

/// A validated `LO,HI` percentile pair: 0 ≤ LO < HI ≤ 100, both finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipPercentiles {
    lo: f64,
    hi: f64,
}

impl ClipPercentiles {
    /// The pair, or a sentence saying why it is not one.
    pub fn new(lo: f64, hi: f64) -> Result<Self, String> {
        for (what, p) in [("LO", lo), ("HI", hi)] {
            if !(0.0..=100.0).contains(&p) {
                return Err(format!(
                    "the {what} percentile is {p}; percentiles lie in [0, 100]"
                ));
            }
        }
        if lo >= hi {
            return Err(format!("LO ({lo}) must be below HI ({hi}), e.g. 0.5,99.5"));
        }
        Ok(Self { lo, hi })
    }

    /// Parses `LO,HI` (e.g. `0.5,99.5`).
    pub fn parse(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let [lo, hi] = parts[..] else {
            return Err(format!(
                "expected LO,HI (two percentiles, e.g. 0.5,99.5), got {s:?}"
            ));
        };
        let num = |p: &str| {
            p.parse::<f64>()
                .map_err(|_| format!("{p:?} is not a number"))
        };
        Self::new(num(lo)?, num(hi)?)
    }

    /// The lower percentile.
    pub fn lo(&self) -> f64 {
        self.lo
    }

    /// The upper percentile.
    pub fn hi(&self) -> f64 {
        self.hi
    }

    /// Whether clipping at these percentiles changes nothing (0 and 100).
    pub fn is_identity(&self) -> bool {
        self.lo == 0.0 && self.hi == 100.0
    }
}

/// A validated arcsinh cofactor: positive and finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cofactor(f64);

impl Cofactor {
    /// The cofactor, or a sentence saying why it is not one.
    pub fn new(c: f64) -> Result<Self, String> {
        if c.is_finite() && c > 0.0 {
            Ok(Self(c))
        } else {
            Err(format!(
                "the arcsinh cofactor is {c}; it must be positive and finite (5 is usual \
                 for mass cytometry, 150 for flow cytometry)"
            ))
        }
    }

    /// Its value.
    pub fn get(&self) -> f64 {
        self.0
    }
}

/// Percentile `p` ∈ [0, 100] of `values` by the linear rule of the module's docs, in f64.
/// Reorders `values` (pass a copy). `None` for an empty slice.
pub fn percentile(values: &mut [f32], p: f64) -> Option<f64> {
    let [v] = percentiles(values, [p])?;
    Some(v)
}

/// Percentiles `ps` (each in [0, 100]; ascending is fastest) of `values` by the linear rule of the
/// module's docs, in f64. Reorders `values` (pass a copy). `None` for an empty slice.
pub fn percentiles<const K: usize>(values: &mut [f32], ps: [f64; K]) -> Option<[f64; K]> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mut out = [0.0; K];
    // Everything left of `done` is ≤ everything from it on: each selection only searches the
    // part at and right of the previous rank.
    let mut done = 0usize;
    for (o, p) in out.iter_mut().zip(ps) {
        let p = p.clamp(0.0, 100.0);
        let h = (n - 1) as f64 * p / 100.0;
        let k = (h.floor() as usize).min(n - 1);
        if k < done {
            // Out of order: search the whole slice again.
            done = 0;
        }
        let rest = &mut values[done..];
        let (_, &mut at, right) = rest.select_nth_unstable_by(k - done, f32::total_cmp);
        let a = at as f64;
        let t = h - k as f64;
        *o = if t > 0.0 && !right.is_empty() {
            let b = right
                .iter()
                .copied()
                .min_by(f32::total_cmp)
                .expect("not empty") as f64;
            (a + t * (b - a)).clamp(a, b)
        } else {
            a
        };
        done = k;
    }
    Some(out)
}

/// Per-channel values of percentiles `lo` and `hi` of an N×`d` voxel-major block.
pub fn channel_percentiles(block: &[f32], d: usize, clip: &ClipPercentiles) -> Vec<[f64; 2]> {
    let n = block.len().checked_div(d).unwrap_or(0);
    let mut column = Vec::with_capacity(n);
    (0..d)
        .map(|c| {
            column.clear();
            column.extend(block.iter().skip(c).step_by(d).copied());
            let [lo, hi] = percentiles(&mut column, [clip.lo, clip.hi]).unwrap_or([0.0; 2]);
            [lo, hi]
        })
        .collect()
}

/// Clips every channel of an N×`d` voxel-major block to its own [`channel_percentiles`].
pub fn clip_channels(block: &mut [f32], d: usize, clip: &ClipPercentiles) {
    if clip.is_identity() || d == 0 {
        return;
    }
    let bounds: Vec<[f32; 2]> = channel_percentiles(block, d, clip)
        .into_iter()
        .map(|[lo, hi]| {
            // Between two f32 order statistics, so the rounding stays within them.
            [lo as f32, hi as f32]
        })
        .collect();
    for row in block.chunks_exact_mut(d) {
        for (v, [lo, hi]) in row.iter_mut().zip(&bounds) {
            *v = v.clamp(*lo, *hi);
        }
    }
}

/// arcsinh(x / c), also where x / c overflows f64 (a tiny cofactor): there
/// arcsinh(y) = sign(y)·(ln 2 + ln|x| − ln c) to double precision.
pub fn asinh_scaled(x: f64, c: Cofactor) -> f64 {
    let y = x / c.0;
    if y.abs() < 1e150 {
        y.asinh()
    } else {
        (std::f64::consts::LN_2 + x.abs().ln() - c.0.ln()).copysign(x)
    }
}

/// Replaces every value of `block` with arcsinh(value / cofactor), computed in f64.
pub fn asinh_values(block: &mut [f32], c: Cofactor) {
    for v in block {
        *v = asinh_scaled(*v as f64, c) as f32;
    }
}

impl Volume {
    /// Clips every channel to its own percentiles `clip` (see the module's docs for the
    /// rule). A constant channel, a 1-voxel volume and 0,100 are left as they are.
    pub fn clip_percentiles(&mut self, clip: &ClipPercentiles) {
        let d = self.channel_count();
        let block = self
            .attributes
            .as_slice_mut()
            .expect("attributes are kept in standard layout");
        clip_channels(block, d, clip);
    }

    /// Replaces every value x with arcsinh(x / cofactor), the transform of cytometry data.
    /// The values stay finite: |x| ≤ 3.4·10³⁸ gives |arcsinh| < 800 for any cofactor.
    pub fn asinh(&mut self, cofactor: Cofactor) {
        let block = self
            .attributes
            .as_slice_mut()
            .expect("attributes are kept in standard layout");
        asinh_values(block, cofactor);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::{Normalisation, SpacingUnit};
    use ndarray::Array2;

    fn clip(lo: f64, hi: f64) -> ClipPercentiles {
        ClipPercentiles::new(lo, hi).unwrap()
    }

    fn volume(values: Vec<f32>, d: usize) -> Volume {
        let n = values.len() / d;
        Volume::new(
            [n, 1, 1],
            [1.0; 3],
            SpacingUnit::Unitless,
            (0..d).map(|c| format!("c{c}")).collect(),
            Array2::from_shape_vec((n, d), values).unwrap(),
            None,
        )
        .unwrap()
    }

    /// Percentile by the textbook rule on a sorted copy, for comparison.
    fn sorted_percentile(values: &[f32], p: f64) -> f64 {
        let mut s = values.to_vec();
        s.sort_by(f32::total_cmp);
        let h = (s.len() - 1) as f64 * p / 100.0;
        let k = h.floor() as usize;
        let a = s[k] as f64;
        match s.get(k + 1) {
            Some(&b) if h > k as f64 => a + (h - k as f64) * (b as f64 - a),
            _ => a,
        }
    }

    #[test]
    fn percentiles_follow_the_linear_rule() {
        // NumPy: np.percentile([1, 2, 3, 4], [0, 25, 50, 90, 100]) = 1, 1.75, 2.5, 3.7, 4.
        let v = [4.0f32, 1.0, 3.0, 2.0];
        for (p, want) in [
            (0.0, 1.0),
            (25.0, 1.75),
            (50.0, 2.5),
            (90.0, 3.7),
            (100.0, 4.0),
        ] {
            let got = percentile(&mut v.clone(), p).unwrap();
            assert!((got - want).abs() < 1e-12, "p{p}: {got} vs {want}");
        }
        // Two at once agree with one at a time and with a full sort, on ties too.
        let v: Vec<f32> = (0..1001).map(|i| ((i * 7919) % 97) as f32 * 0.5).collect();
        for (lo, hi) in [(0.5, 99.5), (0.0, 100.0), (10.0, 10.000001), (33.3, 66.6)] {
            let [a, b] = percentiles(&mut v.clone(), [lo, hi]).unwrap();
            assert_eq!(a, sorted_percentile(&v, lo), "p{lo}");
            assert_eq!(b, sorted_percentile(&v, hi), "p{hi}");
            assert_eq!(a, percentile(&mut v.clone(), lo).unwrap());
        }
        // Out of order works too.
        let [hi, lo] = percentiles(&mut v.clone(), [90.0, 10.0]).unwrap();
        assert_eq!(
            [hi, lo],
            [sorted_percentile(&v, 90.0), sorted_percentile(&v, 10.0)]
        );
        assert_eq!(percentile(&mut [], 50.0), None);
    }

    #[test]
    fn percentiles_are_deterministic_whatever_the_input_order() {
        let v: Vec<f32> = (0..5000).map(|i| ((i * 104_729) % 5003) as f32).collect();
        let mut reversed = v.clone();
        reversed.reverse();
        let a = percentiles(&mut v.clone(), [0.5, 99.5]).unwrap();
        let b = percentiles(&mut reversed, [0.5, 99.5]).unwrap();
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }

    #[test]
    fn clipping_bounds_each_channel_by_its_own_percentiles() {
        // Channel 0: 0..=100 with one hot pixel; channel 1 constant.
        let mut values = Vec::new();
        for i in 0..=100 {
            values.push(if i == 100 { 1e6 } else { i as f32 });
            values.push(7.0);
        }
        let mut v = volume(values, 2);
        v.clip_percentiles(&clip(1.0, 99.0));
        let c0: Vec<f32> = v.attributes().column(0).to_vec();
        assert_eq!(c0[0], 1.0, "p1 of 0..=100 is 1");
        assert_eq!(c0[50], 50.0);
        // p99 lies between 99 and the hot pixel: 99 + 0·(1e6 − 99), since h = 99 exactly.
        assert_eq!(c0[100], 99.0);
        assert!(v.attributes().column(1).iter().all(|&x| x == 7.0));
    }

    #[test]
    fn clipping_at_the_extremes() {
        // 0,100 is the identity, bit for bit.
        let values = vec![-3e38, 1e-30, 3e38, 3e-30, 0.0, -1e-30, 5.0, 2e-30];
        let mut v = volume(values.clone(), 2);
        v.clip_percentiles(&clip(0.0, 100.0));
        assert_eq!(v.attributes_slice(), &values[..]);
        // One voxel, a constant channel: nothing moves.
        let mut one = volume(vec![1e30, -1e-30], 2);
        one.clip_percentiles(&clip(0.5, 99.5));
        assert_eq!(one.attributes_slice(), &[1e30, -1e-30]);
        // Huge and tiny magnitudes: the bounds are exact order statistics or between them.
        let mut v = volume(values, 2);
        v.clip_percentiles(&clip(25.0, 75.0));
        let col = |c: usize| v.attributes().column(c).to_vec();
        assert!(v.attributes_slice().iter().all(|x| x.is_finite()));
        // Channel 0 is −3e38, 3e38, 0, 5: p25 = −3e38 + 0.75·3e38 ≈ −7.5e37, p75 = 5 + 0.25·(3e38 − 5).
        let c0 = col(0);
        assert!((c0[0] as f64 + 7.5e37).abs() < 1e32, "{c0:?}");
        assert!((c0[1] as f64 - 7.5e37).abs() < 1e32, "{c0:?}");
        assert_eq!(c0[2..], [0.0, 5.0]);
        // Channel 1 is 1e-30, 3e-30, −1e-30, 2e-30: p25 = 0.5e-30, p75 = 2.25e-30.
        let c1 = col(1);
        assert!(c1[2] < c1[0] && c1[0] < c1[3] && c1[3] <= c1[1], "{c1:?}");
        assert!((c1[2] as f64 - 0.5e-30).abs() < 1e-36, "{c1:?}");
        assert!((c1[1] as f64 - 2.25e-30).abs() < 1e-36, "{c1:?}");
    }

    #[test]
    fn clipped_values_stay_within_the_channel_and_its_order() {
        let values: Vec<f32> = (0..999).map(|i| ((i * 31) % 211) as f32 - 100.0).collect();
        for (lo, hi) in [(0.5, 99.5), (49.9, 50.1), (0.0, 1e-9), (99.99, 100.0)] {
            let mut v = volume(values.clone(), 3);
            v.clip_percentiles(&clip(lo, hi));
            for c in 0..3 {
                let before: Vec<f32> = values.iter().skip(c).step_by(3).copied().collect();
                let after = v.attributes().column(c).to_vec();
                let [plo, phi] = percentiles(&mut before.clone(), [lo, hi]).unwrap();
                for (b, a) in before.iter().zip(&after) {
                    assert_eq!(*a, b.clamp(plo as f32, phi as f32));
                    assert!(*a as f64 >= plo - 1e-3 && *a as f64 <= phi + 1e-3);
                }
            }
        }
    }

    #[test]
    fn invalid_percentiles_and_cofactors_are_refused_with_a_reason() {
        for s in [
            "99,1", "5,5", "-1,50", "0,100.5", "nan,50", "0,nan", "1", "1,2,3", "a,b", "", "0,inf",
        ] {
            assert!(ClipPercentiles::parse(s).is_err(), "{s:?} accepted");
        }
        assert!(ClipPercentiles::parse("99,1")
            .unwrap_err()
            .contains("below"));
        assert!(ClipPercentiles::parse("0,101")
            .unwrap_err()
            .contains("[0, 100]"));
        assert_eq!(
            ClipPercentiles::parse(" 0.5 , 99.5").unwrap(),
            clip(0.5, 99.5)
        );
        assert!(clip(0.0, 100.0).is_identity() && !clip(0.0, 99.0).is_identity());
        for c in [0.0, -5.0, f64::NAN, f64::INFINITY, -0.0] {
            assert!(Cofactor::new(c).is_err(), "{c}");
        }
        assert_eq!(Cofactor::new(5.0).unwrap().get(), 5.0);
    }

    #[test]
    fn asinh_follows_the_cytometry_convention_and_stays_finite() {
        let c = Cofactor::new(5.0).unwrap();
        for x in [0.0f64, 1.0, -1.0, 5.0, 1000.0, -3e38, 1e-30] {
            let want = (x / 5.0).asinh();
            let got = asinh_scaled(x, c);
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1e-300),
                "{x}: {got}"
            );
        }
        // A tiny cofactor: x / c overflows f64 yet arcsinh stays finite and odd.
        let tiny = Cofactor::new(1e-300).unwrap();
        let big = asinh_scaled(3e38, tiny);
        assert!(big.is_finite() && big > 700.0 && big < 800.0, "{big}");
        assert_eq!(asinh_scaled(-3e38, tiny), -big);
        // Continuous across the switch to the logarithm.
        let at = 1e150 * 1e-300;
        let (below, above) = (asinh_scaled(at * 0.999_999, tiny), asinh_scaled(at, tiny));
        assert!((above - below).abs() < 1e-5, "{below} {above}");
        // Through the volume, followed by min–max as the command line does it.
        let mut v = volume(vec![-3e38, 1e-30, 3e38, 3e-30, 0.0, 2e-30, 7.0, 7.0], 2);
        v.asinh(c);
        v.normalise(Normalisation::MinMax);
        let a = v.attributes_slice();
        assert!(
            a.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)),
            "{a:?}"
        );
        assert_eq!([a[0], a[2]], [0.0, 1.0]);
    }
}
