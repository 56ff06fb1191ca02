//! Random walks on a row-stochastic sparse matrix, reproducible on any number of threads:
//! every walk draws from its own generator, seeded by (seed, scale, start point, walk number).

use super::sparse::Csr;
use crate::volume::prefetch::prefetch;
use std::borrow::Cow;

/// A small, fast, statistically sound generator (SplitMix64) for one walk.
#[derive(Debug, Clone)]
pub struct WalkRng(u64);

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl WalkRng {
    /// The generator of walk `walk` from point `start` at `scale` for `seed`, with `stream`
    /// separating the landmark-selection walks from the area-of-influence walks.
    pub fn new(seed: u64, stream: u64, scale: u64, start: u64, walk: u64) -> Self {
        let mut h = mix(seed ^ 0x9e37_79b9_7f4a_7c15);
        for part in [stream, scale, start, walk] {
            h = mix(h ^ part.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        }
        Self(h)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.0)
    }

    /// A uniform value in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A transition matrix prepared for sampling: each row's cumulative sums.
pub struct Sampler<'a> {
    row_ptr: Cow<'a, [usize]>,
    cols: Cow<'a, [u32]>,
    /// Per-entry cumulative row sums (f32 halves the memory of the largest matrix, T⁰).
    cumulative: Vec<f32>,
}

/// Turns `vals` into each row's running sums (accumulated in f64, stored as f32).
fn accumulate_rows(row_ptr: &[usize], vals: &mut [f32]) {
    for span in row_ptr.windows(2) {
        let mut acc = 0.0f64;
        for v in &mut vals[span[0]..span[1]] {
            acc += *v as f64;
            *v = acc as f32;
        }
    }
}

impl<'a> Sampler<'a> {
    /// Precomputes the cumulative row sums of `matrix`.
    pub fn new(matrix: &'a Csr) -> Self {
        let mut cumulative = matrix.vals.clone();
        accumulate_rows(&matrix.row_ptr, &mut cumulative);
        Self {
            row_ptr: Cow::Borrowed(&matrix.row_ptr),
            cols: Cow::Borrowed(&matrix.cols),
            cumulative,
        }
    }

    /// [`Self::new`] of a matrix needed only for its walks: its values become the cumulative
    /// sums in place, so the two are never held at once (the scale-0 chain, 2.1 GB of values
    /// at the thesis size).
    pub fn from_owned(matrix: Csr) -> Sampler<'static> {
        let Csr {
            row_ptr,
            cols,
            mut vals,
            ..
        } = matrix;
        accumulate_rows(&row_ptr, &mut vals);
        Sampler {
            row_ptr: Cow::Owned(row_ptr),
            cols: Cow::Owned(cols),
            cumulative: vals,
        }
    }

    /// Number of rows (points walked from).
    pub fn nrows(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    /// One step from `from`; `None` when the row is empty (an isolated point).
    pub fn step(&self, from: usize, rng: &mut WalkRng) -> Option<usize> {
        let span = self.row_ptr[from]..self.row_ptr[from + 1];
        if span.is_empty() {
            return None;
        }
        Some(self.cols[self.draw(span, rng)] as usize)
    }

    /// The entry a step along the non-empty row `span` takes: one draw of `rng`.
    fn draw(&self, span: std::ops::Range<usize>, rng: &mut WalkRng) -> usize {
        let cum = &self.cumulative[span.clone()];
        let total = *cum.last().expect("non-empty row");
        let u = (rng.next_f64() * total as f64) as f32;
        span.start + cum.partition_point(|&c| c <= u).min(cum.len() - 1)
    }

    /// [`Self::step`] for every walk of `walks` (position, generator) at once: `moved[w]`
    /// tells whether walk w stepped (false on an empty row, which draws nothing, as `step`
    /// does). The same draws and the same steps as `step` walk by walk.
    ///
    /// A step reads three things that depend on each other (the row's bounds, its cumulative
    /// sums, the chosen column), each a cache miss at the thesis size, while different walks'
    /// reads do not. So the walks go through each read in turn, asking for what the next
    /// pass needs: their misses overlap instead of following one another.
    pub fn step_all(
        &self,
        walks: &mut [(usize, WalkRng)],
        slots: &mut Vec<usize>,
        moved: &mut Vec<bool>,
    ) {
        slots.clear();
        moved.clear();
        // Each row's bounds (asked for by the last pass of the step before); ask for its sums.
        for (at, _) in walks.iter() {
            let (lo, hi) = (self.row_ptr[*at], self.row_ptr[*at + 1]);
            prefetch(&self.cumulative, lo, hi - lo);
            slots.push(lo);
            moved.push(hi > lo);
        }
        // The draw and the slot it picks; ask for that slot's column.
        for (w, (at, rng)) in walks.iter_mut().enumerate() {
            if !moved[w] {
                continue;
            }
            slots[w] = self.draw(slots[w]..self.row_ptr[*at + 1], rng);
            prefetch(&self.cols, slots[w], 1);
        }
        // The step; ask for the bounds of the row the walk is now on.
        for (w, (at, _)) in walks.iter_mut().enumerate() {
            if moved[w] {
                *at = self.cols[slots[w]] as usize;
                prefetch(&self.row_ptr, *at, 2);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_differ_by_every_key_part() {
        let base = WalkRng::new(1, 0, 0, 0, 0).next_u64();
        for rng in [
            WalkRng::new(2, 0, 0, 0, 0),
            WalkRng::new(1, 1, 0, 0, 0),
            WalkRng::new(1, 0, 1, 0, 0),
            WalkRng::new(1, 0, 0, 1, 0),
            WalkRng::new(1, 0, 0, 0, 1),
        ] {
            assert_ne!(rng.clone().next_u64(), base);
        }
    }

    #[test]
    fn steps_follow_the_row_distribution() {
        let m = Csr::from_rows(vec![vec![(1, 0.25), (2, 0.75)], vec![(0, 1.0)], vec![]], 3);
        let s = Sampler::new(&m);
        let mut rng = WalkRng::new(7, 0, 0, 0, 0);
        let hits = (0..20000)
            .filter(|_| s.step(0, &mut rng) == Some(2))
            .count();
        assert!((hits as f64 / 20000.0 - 0.75).abs() < 0.02, "{hits}");
        assert_eq!(s.step(1, &mut rng), Some(0));
        assert_eq!(s.step(2, &mut rng), None);
    }

    /// Walks stepped together take the steps that each takes alone, empty rows included.
    #[test]
    fn walks_stepped_together_step_as_alone() {
        let m = Csr::from_rows(
            vec![
                vec![(1, 0.1), (2, 0.2), (3, 0.7)],
                vec![(0, 0.5), (3, 0.5)],
                vec![],
                vec![(0, 1e-7), (1, 1.0 - 1e-7), (2, 0.3)],
            ],
            4,
        );
        let s = Sampler::new(&m);
        let mut together: Vec<(usize, WalkRng)> = (0..12)
            .map(|w| (w % 4, WalkRng::new(5, 0, 0, w as u64, 0)))
            .collect();
        let mut alone = together.clone();
        let (mut slots, mut moved) = (Vec::new(), Vec::new());
        let mut stuck = 0;
        for _ in 0..50 {
            s.step_all(&mut together, &mut slots, &mut moved);
            for (w, (at, rng)) in alone.iter_mut().enumerate() {
                let step = s.step(*at, rng);
                assert_eq!(moved[w], step.is_some());
                stuck += usize::from(step.is_none());
                if let Some(next) = step {
                    *at = next;
                }
            }
            let pos = |v: &[(usize, WalkRng)]| v.iter().map(|w| w.0).collect::<Vec<_>>();
            assert_eq!(pos(&together), pos(&alone));
        }
        assert!(stuck > 0, "some walk reached the empty row");
        // Their generators drew alike too.
        for (a, b) in together.iter_mut().zip(&mut alone) {
            assert_eq!(a.1.next_u64(), b.1.next_u64());
        }
    }

    /// A sampler that takes its matrix over walks exactly as one that borrows it.
    #[test]
    fn owned_and_borrowed_samplers_step_alike() {
        let m = Csr::from_rows(
            vec![
                vec![(1, 0.1), (2, 0.2), (3, 0.7)],
                vec![(0, 0.5), (3, 0.5)],
                vec![],
                vec![(0, 1e-7), (1, 1.0 - 1e-7)],
            ],
            4,
        );
        let borrowed = Sampler::new(&m);
        let owned = Sampler::from_owned(m.clone());
        assert_eq!(owned.nrows(), 4);
        assert_eq!(owned.cumulative, borrowed.cumulative);
        for from in 0..4 {
            let (mut a, mut b) = (
                WalkRng::new(3, 1, 0, from, 0),
                WalkRng::new(3, 1, 0, from, 0),
            );
            for _ in 0..200 {
                assert_eq!(
                    owned.step(from as usize, &mut a),
                    borrowed.step(from as usize, &mut b)
                );
            }
        }
    }
}
