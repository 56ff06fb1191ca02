//! The cell backend: candidates from the precomputed nearest landmarks of the eight voxels
//! around the sample, refined by a search on the landmark kNN graph.
//!
//! Candidates: the nearest landmarks of the eight corner voxels, plus (both switchable) the
//! nearest landmark of the cell's centre and the previous sample's landmark on the same ray.
//! The search is best-first with a short candidate list ([`CellParams::beam`]); with a list
//! of one it is the plain greedy descent "move to a closer neighbour until none is closer".
//! Plain descent is not enough on noisy data: within a class, a sample (an average of noisy
//! voxels) has many landmarks at nearly the same distance, and descent stops in a shallow
//! local minimum (on the 24³ phantom's finest level 64 % agreement with the exact search at
//! 12 neighbours, against 94 % with a list of 8 at 16 neighbours).
//!
//! The graph matters as much as the list: an exact kNN graph's lists crowd into one
//! direction, so [`super::LevelMaps`] gives the backend a *diversified* graph
//! ([`super::LandmarkGraph::diversified`], HNSW's neighbour-selection rule). Measured on the
//! 64³ × 26 phantom with a synthetic level of 4,096 landmarks (every 64th voxel), 48² rays,
//! lists of 1 / 4 / 8, on a loaded 2-core machine (search time per sample in µs):
//!
//! | graph | agreement with exact | search µs |
//! |---|---|---|
//! | exact kNN, k = 8 | 60 / 76 / 85 % | 0.6–0.9 / 2.0 / 4.0 |
//! | exact kNN, k = 16 | 72 / 89 / 95 % | 0.9–1.1 / 3.0 / 6.0 |
//! | diversified, k = 16 of 48 | 73 / 92 / 97 % | 0.8 / 2.7 / 4.8 |
//! | diversified, k = 24 of 64 | 80 / 95 / 98.6 % | 1.3 / 3.6 / 6.7 |
//! | diversified, k = 32 of 96 | 85 / 97 / 99.1 % | 1.9 / 4.6 / 8.4 |
//!
//! On a real level, harder than that synthetic one, the default is now 48 of 128
//! ([`super::DEFAULT_SEARCH_K`] has the measurement).
//!
//! hnsw_rs with ef = 16 reaches 99.7 % at ≈ 85 µs per sample on the same machine. (The
//! search times were taken with a capped hash set for "visited"; the per-thread stamps used
//! now cut the default's time by roughly a third.) The
//! uniform-cell shortcut rarely fires on this noisy data (4 % of samples), but answers most
//! samples of smooth or coarse data.
//!
//! It needs no search structure, only a per-voxel landmark id, the landmark rows and the
//! landmark neighbour lists, which is why the GPU renderer can run it from three buffers. At a
//! voxel centre its answer is exact: the sample then equals that voxel's attributes, whose
//! exact nearest landmark is a candidate, and every comparison orders by (distance, index)
//! exactly as the exact backend does; extra candidates and a longer search only add
//! candidates, so this holds for every setting, as long as the per-voxel map is exact (brute
//! force; searched maps of very large levels miss on a small measured share of voxels,
//! [`super::MapVerification`]).
//!
//! The uniform-cell shortcut: a Voronoi cell of the landmarks is convex, and a trilinear
//! sample is a convex combination of the corners with non-zero weight, so when all those
//! corners share one nearest landmark the sample's nearest landmark is that one too, and
//! neither interpolation nor distances are needed. Only rounding at a Voronoi boundary (a tie
//! to within a few ulps) can make the exact backend disagree there; [`CellParams`] switches
//! the shortcut off for a search that always runs the descent.

use super::{sq_dist, CellContext, LandmarkGraph, LandmarkSet, MappingError, NearestLandmark};

/// Options of the cell backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CellParams {
    /// Answer uniform cells without interpolating (see the module documentation).
    pub uniform_shortcut: bool,
    /// Add the previous sample's landmark on the same ray to the candidates: consecutive
    /// samples are a fraction of a voxel apart, so it is usually the answer or next to it.
    pub ray_candidate: bool,
    /// Entries of the search's candidate list, 1..=[`MAX_BEAM`]: 1 is plain greedy descent;
    /// more escapes the shallow local minima of noisy data at a few more distances each.
    pub beam: usize,
}

impl Default for CellParams {
    fn default() -> Self {
        Self {
            uniform_shortcut: true,
            ray_candidate: true,
            beam: 8,
        }
    }
}

/// Largest [`CellParams::beam`]. At the thesis size's level 2 (155,436 landmarks) a list of
/// 32 agreed with exact on 0.9898 of samples (`bench --cell-beam 8,24,32`), short of 99 %, so
/// longer lists are allowed. The pool is a stack array of this size whatever the list
/// length: 768 bytes to fill per search, nanoseconds against a search's microseconds.
pub const MAX_BEAM: usize = 64;

/// The search's candidate list: the `cap` best (distance, landmark) pairs seen, ascending,
/// with a flag for those whose neighbours were already measured.
struct Pool {
    items: [(f32, u32, bool); MAX_BEAM],
    len: usize,
    cap: usize,
}

impl Pool {
    #[inline(always)]
    fn new(cap: usize) -> Self {
        Self {
            items: [(f32::INFINITY, u32::MAX, false); MAX_BEAM],
            len: 0,
            cap: cap.clamp(1, MAX_BEAM),
        }
    }

    #[inline(always)]
    fn offer(&mut self, d: f32, id: u32) {
        let key = (d, id);
        if self.len == self.cap && key >= (self.items[self.len - 1].0, self.items[self.len - 1].1) {
            return;
        }
        let mut at = self.len.min(self.cap - 1);
        while at > 0 && key < (self.items[at - 1].0, self.items[at - 1].1) {
            self.items[at] = self.items[at - 1];
            at -= 1;
        }
        self.items[at] = (d, id, false);
        self.len = (self.len + 1).min(self.cap);
    }

    #[inline(always)]
    fn next_unexpanded(&mut self) -> Option<u32> {
        let item = self.items[..self.len].iter_mut().find(|e| !e.2)?;
        item.2 = true;
        Some(item.1)
    }

    #[inline(always)]
    fn best(&self) -> u32 {
        self.items[0].1
    }
}

/// Landmarks already measured in one search: one generation stamp per landmark, so that a
/// check is one load and starting a search costs nothing (no set to clear).
struct Visited<'m> {
    marks: &'m mut [u32],
    generation: u32,
}

impl Visited<'_> {
    /// True when `id` was not yet measured in this search (and now counts as measured).
    #[inline(always)]
    fn insert(&mut self, id: u32) -> bool {
        let m = &mut self.marks[id as usize];
        if *m == self.generation {
            false
        } else {
            *m = self.generation;
            true
        }
    }
}

/// One thread's stamps and current generation, grown to the largest level seen.
struct Stamps {
    marks: Vec<u32>,
    generation: u32,
}

impl Stamps {
    /// An empty visited set for the next search.
    #[inline(always)]
    fn fresh(&mut self) -> Visited<'_> {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // After 2³² searches the stamps wrap: clear them once.
            self.marks.fill(0);
            self.generation = 1;
        }
        Visited {
            marks: &mut self.marks,
            generation: self.generation,
        }
    }
}

thread_local! {
    static STAMPS: std::cell::RefCell<Stamps> = const {
        std::cell::RefCell::new(Stamps { marks: Vec::new(), generation: 0 })
    };
}

/// Runs `f` on this thread's stamps, sized for `landmarks`.
fn with_stamps<R>(landmarks: usize, f: impl FnOnce(&mut Stamps) -> R) -> R {
    STAMPS.with(|cell| {
        let mut stamps = cell.borrow_mut();
        if stamps.marks.len() < landmarks {
            stamps.marks.resize(landmarks, 0);
        }
        f(&mut stamps)
    })
}

/// What searches cost: the work the GPU budget is made of (see the README's "GPU time budget").
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SearchCost {
    /// Searches run.
    pub searches: u64,
    /// Of them, answered by the uniform-cell shortcut.
    pub shortcut: u64,
    /// Landmark distances measured.
    pub distances: u64,
    /// Candidate-list entries expanded (each reads one graph row).
    pub expansions: u64,
}

impl SearchCost {
    /// Distances per search that ran the descent.
    pub fn distances_per_search(&self) -> f64 {
        self.distances as f64 / (self.searches - self.shortcut).max(1) as f64
    }

    /// Expansions per search that ran the descent.
    pub fn expansions_per_search(&self) -> f64 {
        self.expansions as f64 / (self.searches - self.shortcut).max(1) as f64
    }
}

/// Counts a search's work; the plain search counts nothing at no cost.
trait Tally {
    fn shortcut(&mut self) {}
    fn distance(&mut self) {}
    fn expansion(&mut self) {}
}

struct NoTally;
impl Tally for NoTally {}

impl Tally for SearchCost {
    fn shortcut(&mut self) {
        self.shortcut += 1;
    }
    fn distance(&mut self) {
        self.distances += 1;
    }
    fn expansion(&mut self) {
        self.expansions += 1;
    }
}

/// The nearest landmark of `sample` (padded) that a best-first search with a list of `beam`
/// entries finds on `graph`, starting from `seeds`; `None` without a seed in range. The level
/// maps use it where brute force over every landmark would take hours.
pub fn seeded_search(
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    sample: &[f32],
    seeds: impl IntoIterator<Item = u32>,
    beam: usize,
) -> Option<u32> {
    let l = landmarks.len();
    with_stamps(l, |stamps| {
        let mut seen = stamps.fresh();
        let mut pool = Pool::new(beam);
        let seeds = seeds.into_iter().filter(|&c| (c as usize) < l);
        best_first(
            landmarks,
            graph,
            sample,
            seeds,
            &mut pool,
            &mut seen,
            &mut NoTally,
            landmarks.outgrows_cache(),
        );
        (pool.len > 0).then(|| pool.best())
    })
}

/// Measures the `seeds` (each once), then runs a best-first search on `graph` with `pool`'s
/// list: expand the best unexpanded entry until all are expanded. Every comparison orders by
/// (distance, index), and the list only ever improves, so it ends. `batched` measures in
/// prefetched batches (for rows that outgrow the cache; see [`measure`]): the same answer.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn best_first(
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    sample: &[f32],
    seeds: impl Iterator<Item = u32>,
    pool: &mut Pool,
    seen: &mut Visited<'_>,
    tally: &mut impl Tally,
    batched: bool,
) {
    // Neighbouring corners usually share candidates: each is measured once.
    measure(landmarks, sample, seeds, pool, seen, tally, batched);
    while let Some(at) = pool.next_unexpanded() {
        tally.expansion();
        let neighbours = graph.neighbours(at as usize).iter().copied();
        measure(landmarks, sample, neighbours, pool, seen, tally, batched);
    }
}

/// Offers `pool` every landmark of `candidates` not yet measured, in order: in prefetched
/// batches ([`measure_unseen`]) or one by one. Rows that fit in cache gain nothing from
/// prefetching and pay for the batching (13 % per query on the criterion bench's 2,048
/// landmarks), so callers batch only where [`LandmarkSet::outgrows_cache`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn measure(
    landmarks: &LandmarkSet,
    sample: &[f32],
    candidates: impl Iterator<Item = u32>,
    pool: &mut Pool,
    seen: &mut Visited<'_>,
    tally: &mut impl Tally,
    batched: bool,
) {
    if batched {
        return measure_unseen(landmarks, sample, candidates, pool, seen, tally);
    }
    for c in candidates {
        if seen.insert(c) {
            tally.distance();
            pool.offer(sq_dist(landmarks.row(c as usize), sample), c);
        }
    }
}

/// Offers `pool` every landmark of `candidates` not yet measured, in order. A large level's
/// rows do not fit in cache and candidates lie anywhere in it, so a batch is marked and its
/// rows asked for before any is measured: the loads overlap, and the distances, the offers
/// and the answer stay those of one-by-one measuring.
#[inline(always)]
fn measure_unseen(
    landmarks: &LandmarkSet,
    sample: &[f32],
    mut candidates: impl Iterator<Item = u32>,
    pool: &mut Pool,
    seen: &mut Visited<'_>,
    tally: &mut impl Tally,
) {
    loop {
        let mut batch = [0u32; PREFETCH_BATCH];
        let mut n = 0;
        for c in candidates.by_ref() {
            if seen.insert(c) {
                landmarks.prefetch_row(c as usize);
                batch[n] = c;
                n += 1;
                if n == PREFETCH_BATCH {
                    break;
                }
            }
        }
        for &c in &batch[..n] {
            tally.distance();
            pool.offer(sq_dist(landmarks.row(c as usize), sample), c);
        }
        if n < PREFETCH_BATCH {
            return;
        }
    }
}

/// Candidates whose rows a search asks for at once: enough to overlap many loads, few enough
/// for the core's outstanding-miss slots (a row is two or three cache lines).
const PREFETCH_BATCH: usize = 16;

/// Nearest landmark by corner candidates and a short best-first search on a landmark graph.
#[derive(Debug, Clone, Copy)]
pub struct CellBackend<'a> {
    landmarks: &'a LandmarkSet,
    voxel_nearest: &'a [u32],
    cell_nearest: Option<&'a [u32]>,
    graph: &'a LandmarkGraph,
    params: CellParams,
}

impl<'a> CellBackend<'a> {
    /// The backend over `landmarks`, the per-voxel nearest landmark `voxel_nearest`, the
    /// optional per-cell-centre nearest landmark `cell_nearest` (one more candidate per
    /// sample, see [`super::cell_centre_map`]) and the landmark graph `graph`, checking that
    /// they belong together.
    pub fn new(
        landmarks: &'a LandmarkSet,
        voxel_nearest: &'a [u32],
        cell_nearest: Option<&'a [u32]>,
        graph: &'a LandmarkGraph,
        params: CellParams,
    ) -> Result<Self, MappingError> {
        let l = landmarks.len();
        if graph.len() != l {
            return Err(MappingError::LengthMismatch {
                what: "landmark graph rows vs landmarks",
                expected: l,
                found: graph.len(),
            });
        }
        if let Some(cells) = cell_nearest {
            // One cell per grid voxel: as many as the rows, or more in a masked volume.
            if cells.len() < voxel_nearest.len() {
                return Err(MappingError::LengthMismatch {
                    what: "per-cell vs per-voxel nearest landmarks",
                    expected: voxel_nearest.len(),
                    found: cells.len(),
                });
            }
        }
        let mut all = voxel_nearest.iter().chain(cell_nearest.unwrap_or(&[]));
        if let Some(&bad) = all.find(|&&n| n as usize >= l) {
            return Err(MappingError::IndexOutOfRange {
                what: "per-voxel nearest landmark",
                index: bad as usize,
                len: l,
            });
        }
        Ok(Self {
            landmarks,
            voxel_nearest,
            cell_nearest,
            graph,
            params,
        })
    }

    /// The one nearest landmark shared by every corner with non-zero weight, if there is one.
    #[inline(always)]
    fn uniform(&self, ctx: &CellContext) -> Option<u32> {
        let mut id = u32::MAX;
        for (&c, &w) in ctx.corners.iter().zip(&ctx.weights) {
            if w > 0.0 {
                let n = self.voxel_nearest[c as usize];
                if id == u32::MAX {
                    id = n;
                } else if id != n {
                    return None;
                }
            }
        }
        (id != u32::MAX).then_some(id)
    }

    #[inline(always)]
    fn search(
        &self,
        sample: &[f32],
        ctx: &CellContext,
        previous: Option<u32>,
        seen: &mut Visited<'_>,
    ) -> u32 {
        self.search_tallied(sample, ctx, previous, seen, &mut NoTally)
    }

    /// The answers for consecutive samples of one ray (`samples` padded, back to back), and
    /// what the searches cost.
    pub fn search_cost(&self, samples: &[f32], ctxs: &[CellContext]) -> (Vec<u32>, SearchCost) {
        let stride = self.landmarks.stride();
        let mut cost = SearchCost::default();
        let mut previous = None;
        let ids = with_stamps(self.landmarks.len(), |stamps| {
            samples
                .chunks_exact(stride)
                .zip(ctxs)
                .map(|(s, ctx)| {
                    cost.searches += 1;
                    let id = self.search_tallied(s, ctx, previous, &mut stamps.fresh(), &mut cost);
                    previous = Some(id);
                    id
                })
                .collect()
        });
        (ids, cost)
    }

    #[inline(always)]
    fn search_tallied(
        &self,
        sample: &[f32],
        ctx: &CellContext,
        previous: Option<u32>,
        seen: &mut Visited<'_>,
        tally: &mut impl Tally,
    ) -> u32 {
        if self.params.uniform_shortcut {
            if let Some(l) = self.uniform(ctx) {
                tally.shortcut();
                return l;
            }
        }
        let mut pool = Pool::new(self.params.beam);
        let starts = ctx
            .corners
            .iter()
            .map(|&c| Some(self.voxel_nearest[c as usize]));
        let extra = [
            self.cell_nearest.map(|cells| cells[ctx.cell as usize]),
            previous.filter(|&p| self.params.ray_candidate && (p as usize) < self.landmarks.len()),
        ];
        // A list of `beam` entries; greedy descent when `beam` is 1.
        best_first(
            self.landmarks,
            self.graph,
            sample,
            starts.chain(extra).flatten(),
            &mut pool,
            seen,
            tally,
            self.landmarks.outgrows_cache(),
        );
        pool.best()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn batch_avx2(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        // The generic loop compiled for 256-bit lanes: identical arithmetic, so identical ids.
        self.batch_generic(samples, ctxs, out, previous)
    }

    #[inline(always)]
    fn batch_generic(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        mut previous: Option<u32>,
    ) {
        let stride = self.landmarks.stride();
        with_stamps(self.landmarks.len(), |stamps| {
            for ((s, ctx), o) in samples.chunks_exact(stride).zip(ctxs).zip(out.iter_mut()) {
                *o = self.search(s, ctx, previous, &mut stamps.fresh());
                previous = Some(*o);
            }
        })
    }
}

impl NearestLandmark for CellBackend<'_> {
    fn name(&self) -> &'static str {
        "cell"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn voxel_count(&self) -> Option<usize> {
        Some(self.voxel_nearest.len())
    }

    fn cell_count(&self) -> Option<usize> {
        self.cell_nearest.map(<[u32]>::len)
    }

    fn needs_sample(&self, ctx: &CellContext) -> bool {
        !(self.params.uniform_shortcut && self.uniform(ctx).is_some())
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        with_stamps(self.landmarks.len(), |stamps| {
            self.search(sample, ctx, None, &mut stamps.fresh())
        })
    }

    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.batch_avx2(samples, ctxs, out, previous) };
                return;
            }
        }
        self.batch_generic(samples, ctxs, out, previous)
    }
}

#[cfg(test)]
mod tests {
    use super::{best_first, with_stamps, Pool, SearchCost};
    use crate::dr::walk::WalkRng;
    use crate::mapping::{LandmarkGraph, LandmarkSet};

    /// Prefetched batches and one-by-one measuring must find the same landmark with the same
    /// work, at every list length, including lists longer than a batch of candidates.
    #[test]
    fn batched_and_one_by_one_searches_agree() {
        let (l, d, k) = (3_000usize, 5usize, 40usize);
        let mut rng = WalkRng::new(7, 0, 0, 0, 0);
        let mut next = move || rng.next_u64();
        let attributes: Vec<f32> = (0..l * d).map(|_| (next() % 997) as f32).collect();
        let ids: Vec<u32> = (0..l as u32).collect();
        let set = LandmarkSet::new(&attributes, d, &ids).unwrap();
        let rows: Vec<u32> = (0..l * k).map(|_| (next() % l as u64) as u32).collect();
        let graph = LandmarkGraph::nearest_of(&rows, k, k);
        for beam in [1, 8, 17, 64] {
            for _ in 0..50 {
                let mut sample = vec![0.0f32; set.stride()];
                sample[..d]
                    .iter_mut()
                    .for_each(|x| *x = (next() % 997) as f32);
                let seeds: Vec<u32> = (0..20).map(|_| (next() % l as u64) as u32).collect();
                let run = |batched: bool| {
                    with_stamps(l, |stamps| {
                        let mut pool = Pool::new(beam);
                        let mut cost = SearchCost::default();
                        best_first(
                            &set,
                            &graph,
                            &sample,
                            seeds.iter().copied(),
                            &mut pool,
                            &mut stamps.fresh(),
                            &mut cost,
                            batched,
                        );
                        (pool.best(), cost)
                    })
                };
                assert_eq!(run(true), run(false), "beam {beam}");
            }
        }
    }
}
