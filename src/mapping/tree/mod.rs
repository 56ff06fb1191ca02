//! The tree backend: an exact nearest-landmark search over a ball tree of the level's
//! landmarks, with no per-cell table, so it costs nothing per cell and nothing per frame
//! beyond the samples it answers.
//!
//! # Why the answer is the exact backend's
//!
//! Each node of the tree holds a run of landmarks and a ball `B(c, R)` around all of them: an
//! f32 centre `c` and a radius `R` measured in f64 from `c` itself, enlarged by its own
//! rounding. The renderer's squared distance is the f32 sum of [`super::sq_dist`], a sum of
//! non-negative terms rounded at most `S/8 + 5` times each (`S` the padded row length), so it
//! is within a relative `γ ≤ (S/8 + 5)·u` of the true square (`u = 2⁻²⁴`), except for what
//! gradual underflow loses: less than `2⁻¹²⁶` a term, `τ = (S + 8)·2⁻¹²⁶` in all. Write
//! `ε = max(10⁻⁴, 8D·u) > γ`. For a sample `x`, the computed `s̃ = sq_dist(x, c)` gives
//! `|x − c| ≥ √((s̃ − τ)(1 − ε)) =: a` (an overflowed `s̃` is taken as `f32::MAX`), and for
//! any landmark `l` of the node `|x − l| ≥ a − R =: b`, so when `b > 0` the computed distance
//! of `l` is at least `b²(1 − ε) − τ`. A node is passed over only when
//! `b²(1 − ε) − τ` is *strictly* above the best computed distance found so far, so none of its
//! landmarks can equal or beat the answer: the landmarks scanned hold every one whose computed
//! distance is at most the final best, and the scan orders them by (f32 distance, index) with
//! the exact backend's arithmetic ([`super::block_distances`], lane for lane [`super::sq_dist`]).
//! Hence the same landmark, ties included. Ties are taken among finite distances only, and a
//! sample none of whose distances is finite gets landmark 0, as from the exact backend; while
//! the best is +∞ nothing is passed over, so such a sample is a full scan. A node whose
//! centre is not finite (a NaN or infinite row, which the loaders refuse) has an infinite
//! radius and is never passed over.
//!
//! # Cost
//!
//! The tree is built per level in `O(L log L · D)`: each node splits its landmarks at the
//! median of their projections on the line between two far-apart members. A query starts from
//! the previous sample's landmark on the ray (consecutive samples are near, so its distance is
//! a tight first bound) and visits the nearer child first. How much it passes over depends on
//! the data: well-separated classes are passed over whole; inside one noisy class in many
//! channels the balls overlap and most of the class is scanned.

use super::{block_distances, sq_dist, CellContext, LandmarkSet, NearestLandmark, LANES};

mod classes;
pub use classes::TreeClasses;
use std::sync::atomic::{AtomicU64, Ordering};

/// Landmarks per leaf at most: sixteen blocks of eight (4 and 32 blocks were slower on 42,000
/// clustered landmarks in 26 channels: more bounds per distance, or less passed over).
const LEAF: usize = 16 * LANES;

/// Room for the search's pending nodes: a node of `n > LEAF` landmarks splits into halves of at
/// most `⌈n/2⌉`, so below 2³² landmarks the tree has fewer than 32 levels, and a search holds
/// at most one pending sibling per level and two children.
const MAX_DEPTH: usize = 64;

/// One node: a run of leaf blocks and, for inner nodes, its two children.
#[derive(Debug, Clone)]
struct Node {
    /// First block of the node's run (blocks of [`LandmarkTree::blocks`]).
    first_block: u32,
    /// Blocks in the run.
    block_count: u32,
    /// Children (`0` for a leaf: the root is never a child).
    children: [u32; 2],
    /// Radius of the ball around [`LandmarkTree::centres`]' row of this node, enlarged by its
    /// own rounding.
    radius: f64,
}

/// A ball tree over one level's landmarks, in the block layout of [`LandmarkSet`].
#[derive(Debug)]
pub struct LandmarkTree {
    stride: usize,
    landmarks: usize,
    nodes: Vec<Node>,
    /// Node centres, one padded f32 row (`stride` values) per node.
    centres: Vec<f32>,
    /// The landmarks in tree order, as blocks of eight lanes (`block[channel][lane]`); lanes
    /// past a leaf's landmarks are +∞.
    blocks: Vec<[f32; LANES]>,
    /// The landmark of each lane of [`Self::blocks`], `u32::MAX` for padding lanes.
    ids: Vec<u32>,
    /// `ε` of the module documentation.
    eps: f64,
    /// `τ` of the module documentation.
    tiny: f64,
    /// Searches answered through [`TreeBackend`] and the leaf lanes they scanned, for reports.
    searches: AtomicU64,
    scanned: AtomicU64,
}

/// How much of the tree the searches scanned.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TreeScan {
    /// Searches counted.
    pub searches: u64,
    /// Landmark distances measured per search, leaf padding included (the hint's not).
    pub distances_per_search: f64,
    /// That as a share of the level's landmarks (1.0: as many as the exact backend's scan).
    pub share_of_level: f64,
}

impl LandmarkTree {
    /// The tree over `landmarks` (deterministic: the same set gives the same tree).
    pub fn build(landmarks: &LandmarkSet) -> Self {
        let (channels, stride, n) = (landmarks.channels(), landmarks.stride(), landmarks.len());
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut tree = Self {
            stride,
            landmarks: n,
            nodes: Vec::new(),
            centres: Vec::new(),
            blocks: Vec::new(),
            ids: Vec::new(),
            eps: (8.0 * channels as f64 * f32::EPSILON as f64 / 2.0).max(1e-4),
            tiny: (stride + LANES) as f64 * f32::MIN_POSITIVE as f64,
            searches: AtomicU64::new(0),
            scanned: AtomicU64::new(0),
        };
        tree.split(landmarks, &mut order);
        tree
    }

    /// What the searches through [`TreeBackend`] have scanned so far.
    pub fn scan(&self) -> TreeScan {
        let searches = self.searches.load(Ordering::Relaxed);
        let per = self.scanned.load(Ordering::Relaxed) as f64 / searches.max(1) as f64;
        TreeScan {
            searches,
            distances_per_search: per,
            share_of_level: per / self.landmarks.max(1) as f64,
        }
    }

    /// Adds searches made outside [`TreeBackend`] (searches, leaf lanes scanned) to
    /// [`Self::scan`]'s counts.
    pub fn add_counts(&self, (searches, scanned): (u64, u64)) {
        self.searches.fetch_add(searches, Ordering::Relaxed);
        self.scanned.fetch_add(scanned, Ordering::Relaxed);
    }

    /// Builds the node over `members` (which it reorders) and returns its index.
    fn split(&mut self, set: &LandmarkSet, members: &mut [u32]) -> u32 {
        let id = self.nodes.len() as u32;
        let (centre, radius) = ball(set, members);
        self.centres.extend_from_slice(&centre);
        self.centres
            .resize(self.centres.len() + self.stride - centre.len(), 0.0);
        self.nodes.push(Node {
            first_block: 0,
            block_count: 0,
            children: [0, 0],
            radius,
        });
        if members.len() <= LEAF {
            let first = self.blocks.len() / self.stride;
            for chunk in members.chunks(LANES) {
                let base = self.blocks.len();
                self.blocks
                    .resize(base + self.stride, [f32::INFINITY; LANES]);
                for (lane, &l) in chunk.iter().enumerate() {
                    super::put_lane(&mut self.blocks[base..], lane, set.row(l as usize));
                }
                self.ids.extend(chunk.iter().copied());
                self.ids
                    .resize(self.ids.len() + LANES - chunk.len(), u32::MAX);
            }
            let node = &mut self.nodes[id as usize];
            node.first_block = first as u32;
            node.block_count = members.len().div_ceil(LANES) as u32;
            return id;
        }
        order_along_spread(set, members);
        let (near, far) = members.split_at_mut(members.len() / 2);
        let a = self.split(set, near);
        let b = self.split(set, far);
        self.nodes[id as usize].children = [a, b];
        id
    }

    /// The exact nearest landmark of padded `q` and its squared distance, as
    /// [`LandmarkSet::nearest`] gives them; `hint`, a landmark that is probably near, only
    /// changes the time.
    pub fn nearest(&self, set: &LandmarkSet, q: &[f32], hint: Option<u32>) -> (u32, f32) {
        self.nearest_counted(set, q, hint).0
    }

    /// [`Self::nearest`] and the leaf lanes it scanned.
    pub fn nearest_counted(
        &self,
        set: &LandmarkSet,
        q: &[f32],
        hint: Option<u32>,
    ) -> ((u32, f32), u64) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.nearest_avx2(set, q, hint) };
            }
        }
        self.nearest_generic(set, q, hint)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn nearest_avx2(
        &self,
        set: &LandmarkSet,
        q: &[f32],
        hint: Option<u32>,
    ) -> ((u32, f32), u64) {
        // The generic code compiled for 256-bit lanes, without fused multiply-add: the same
        // results.
        self.nearest_generic(set, q, hint)
    }

    #[inline(always)]
    fn nearest_generic(
        &self,
        set: &LandmarkSet,
        q: &[f32],
        hint: Option<u32>,
    ) -> ((u32, f32), u64) {
        let mut scanned = 0u64;
        let mut best = (f32::INFINITY, u32::MAX);
        if let Some(h) = hint.filter(|&h| (h as usize) < self.landmarks) {
            let d = sq_dist(q, set.row(h as usize));
            // Only a finite distance: the scan never answers with a NaN or +∞ one (it then
            // falls back to landmark 0, as the exact backend does).
            if d < f32::INFINITY {
                best = (d, h);
            }
        }
        // (node, lower bound of its squared distances, ε applied): at most one pending
        // sibling per level of the tree, and the halving splits keep it under
        // `MAX_DEPTH` levels.
        let mut stack = [(0u32, 0.0f64); MAX_DEPTH];
        let mut pending = 1;
        // A node is passed over only when its bound is strictly above the best; a NaN bound
        // passes nothing over.
        let passed_over = |bound: f64, best: f32| bound > best as f64;
        while pending > 0 {
            pending -= 1;
            let (node, bound) = stack[pending];
            if passed_over(bound, best.0) {
                continue;
            }
            let n = &self.nodes[node as usize];
            if n.children[0] == 0 {
                scanned += (n.block_count as usize * LANES) as u64;
                self.scan_leaf(n, q, &mut best);
                continue;
            }
            let [a, b] = n.children;
            let (ba, bb) = (self.bound(a, q), self.bound(b, q));
            // The nearer child is popped first.
            let (first, second) = if ba <= bb {
                ((a, ba), (b, bb))
            } else {
                ((b, bb), (a, ba))
            };
            for (child, bound) in [second, first] {
                if !passed_over(bound, best.0) {
                    stack[pending] = (child, bound);
                    pending += 1;
                }
            }
        }
        if best.1 == u32::MAX {
            best = (f32::INFINITY, 0);
        }
        ((best.1, best.0), scanned)
    }

    /// Lower bound on the computed squared distance from `q` to any landmark of `node`
    /// (module documentation); 0, which passes nothing over, when `q` or the centre is not
    /// finite.
    #[inline(always)]
    fn bound(&self, node: u32, q: &[f32]) -> f64 {
        let c = &self.centres[node as usize * self.stride..(node as usize + 1) * self.stride];
        let s = sq_dist(q, c);
        if s.is_nan() {
            return 0.0;
        }
        let s = s.min(f32::MAX) as f64;
        let gap =
            ((s - self.tiny).max(0.0) * (1.0 - self.eps)).sqrt() - self.nodes[node as usize].radius;
        if gap > 0.0 {
            gap * gap * (1.0 - self.eps) - self.tiny
        } else {
            0.0
        }
    }

    /// Offers every landmark of leaf `n` to `best`, ordered by (distance, index).
    #[inline(always)]
    fn scan_leaf(&self, n: &Node, q: &[f32], best: &mut (f32, u32)) {
        let first = n.first_block as usize;
        for b in first..first + n.block_count as usize {
            let d = block_distances(&self.blocks[b * self.stride..(b + 1) * self.stride], q);
            // Most blocks hold nothing at or below the best: one comparison of their least
            // (a NaN lane, which is never an answer, drops out of the minimum).
            if d.iter().fold(f32::INFINITY, |m, &x| m.min(x)) > best.0 {
                continue;
            }
            for (lane, &dl) in d.iter().enumerate() {
                let id = self.ids[b * LANES + lane];
                // Ties only among finite distances: the exact backend never answers +∞.
                if dl < best.0 || (dl == best.0 && id < best.1 && dl < f32::INFINITY) {
                    *best = (dl, id);
                }
            }
        }
    }
}

/// The mean of `members`' rows, rounded to f32, and the largest distance from that f32 centre
/// (measured in f64), enlarged to cover its own rounding.
fn ball(set: &LandmarkSet, members: &[u32]) -> (Vec<f32>, f64) {
    let d = set.channels();
    let mut sum = vec![0.0f64; d];
    for &l in members {
        for (c, &x) in sum.iter_mut().zip(set.row(l as usize)) {
            *c += x as f64;
        }
    }
    let inv = 1.0 / members.len().max(1) as f64;
    let centre: Vec<f32> = sum.iter().map(|&c| (c * inv) as f32).collect();
    let radius = members
        .iter()
        .map(|&l| {
            centre
                .iter()
                .zip(set.row(l as usize))
                .map(|(&c, &x)| (x as f64 - c as f64) * (x as f64 - c as f64))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0f64, f64::max);
    if !centre.iter().all(|c| c.is_finite()) {
        // A non-finite row (only from a caller that skipped the loaders' checks) makes the
        // centre meaningless: an infinite ball, never passed over.
        return (centre, f64::INFINITY);
    }
    // Each squared difference of two f32 values is exact in f64 to a relative 2⁻⁵²; the sum
    // of D of them and the root stay far below a relative 10⁻¹⁰.
    (centre, radius * (1.0 + 1e-10))
}

/// Reorders `members` by their projection on the line from one far member `a` to the member
/// `b` farthest from `a` (ties by index), so that the halves split the node along its spread.
fn order_along_spread(set: &LandmarkSet, members: &mut [u32]) {
    let row = |l: u32| set.row(l as usize);
    // Each member's distance measured once; ties go to the lower index.
    let farthest = |from: &[f32], members: &[u32]| {
        members
            .iter()
            .map(|&l| (sq_dist(from, row(l)), l))
            .max_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)))
            .map_or(members[0], |(_, l)| l)
    };
    let a = farthest(row(members[0]), members);
    let b = farthest(row(a), members);
    let dir: Vec<f64> = row(b)
        .iter()
        .zip(row(a))
        .map(|(&x, &y)| x as f64 - y as f64)
        .collect();
    let key = |l: u32| -> f64 {
        row(l)
            .iter()
            .zip(&dir)
            .map(|(&x, &w)| x as f64 * w)
            .sum::<f64>()
    };
    let mut keyed: Vec<(f64, u32)> = members.iter().map(|&l| (key(l), l)).collect();
    let mid = keyed.len() / 2;
    keyed.select_nth_unstable_by(mid, |x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    for (m, (_, l)) in members.iter_mut().zip(keyed) {
        *m = l;
    }
}

/// The tree backend over one level: exact answers from [`LandmarkTree`].
#[derive(Debug)]
pub struct TreeBackend<'a> {
    landmarks: &'a LandmarkSet,
    tree: &'a LandmarkTree,
    /// Whether the renderer may settle whole cells by [`LandmarkTree::settles`].
    settling: bool,
}

impl<'a> TreeBackend<'a> {
    /// The backend over `landmarks` and its `tree` ([`LandmarkTree::build`] of them).
    pub fn new(landmarks: &'a LandmarkSet, tree: &'a LandmarkTree) -> Self {
        Self {
            landmarks,
            tree,
            settling: true,
        }
    }

    /// The same backend, letting the renderer settle cells by class (the default) or not.
    pub fn with_settling(mut self, on: bool) -> Self {
        self.settling = on;
        self
    }
}

impl NearestLandmark for TreeBackend<'_> {
    fn name(&self) -> &'static str {
        "tree"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn settling_tree(&self) -> Option<(&LandmarkSet, &LandmarkTree)> {
        self.settling.then_some((self.landmarks, self.tree))
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        let mut out = [0u32];
        self.nearest_batch(sample, std::slice::from_ref(ctx), &mut out, None);
        out[0]
    }

    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        let stride = self.landmarks.stride();
        let (mut hint, mut searches, mut scanned) = (previous, 0u64, 0u64);
        for (s, o) in samples
            .chunks_exact(stride)
            .zip(out.iter_mut())
            .take(ctxs.len())
        {
            let ((id, _), lanes) = self.tree.nearest_counted(self.landmarks, s, hint);
            *o = id;
            hint = Some(id);
            searches += 1;
            scanned += lanes;
        }
        // One update per batch: two threads adding per sample would share the line.
        self.tree.searches.fetch_add(searches, Ordering::Relaxed);
        self.tree.scanned.fetch_add(scanned, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::LandmarkTree;
    use crate::dr::walk::WalkRng;
    use crate::mapping::LandmarkSet;

    fn check(set: &LandmarkSet, queries: &[Vec<f32>]) {
        let tree = LandmarkTree::build(set);
        let mut padded = vec![0.0f32; set.stride()];
        for (i, q) in queries.iter().enumerate() {
            set.pad_into(q, &mut padded);
            let want = set.nearest(&padded);
            for hint in [None, Some(0), Some((i % set.len()) as u32), Some(u32::MAX)] {
                let got = tree.nearest(set, &padded, hint);
                assert_eq!(
                    (got.0, got.1.to_bits()),
                    (want.0, want.1.to_bits()),
                    "query {i}, hint {hint:?}"
                );
            }
        }
    }

    /// `k` cluster centres in `[0, width]^d` (`[d, k, n]`), then `n` rows, row `i` the centre
    /// `i mod k` plus uniform noise in [0, 1], times `scale` plus `offset`.
    pub(super) fn clustered(
        u: &mut impl FnMut() -> f32,
        [d, k, n]: [usize; 3],
        width: f32,
        (scale, offset): (f32, f32),
    ) -> (Vec<Vec<f32>>, Vec<f32>) {
        let centres: Vec<Vec<f32>> = (0..k)
            .map(|_| (0..d).map(|_| u() * width).collect())
            .collect();
        let rows = (0..n)
            .flat_map(|i| {
                let c = &centres[i % k];
                (0..d)
                    .map(|j| (c[j] + u()) * scale + offset)
                    .collect::<Vec<_>>()
            })
            .collect();
        (centres, rows)
    }

    /// Uniform values in [0, 1] from `seed`.
    pub(super) fn rng_values(seed: u64) -> impl FnMut() -> f32 {
        let mut rng = WalkRng::new(seed, 0, 0, 0, 0);
        move || (rng.next_u64() % 1_000_001) as f32 / 1_000_000.0
    }

    /// Clustered landmarks (the case the tree is for) and uniform ones, in 3 and 26
    /// channels: every answer and distance is the brute-force scan's.
    #[test]
    fn tree_answers_are_the_exact_backends_bit_for_bit() {
        for (d, classes) in [(3usize, 1usize), (26, 1), (26, 6), (5, 40)] {
            let mut u = rng_values(d as u64 * 31 + classes as u64);
            let n = 2_000;
            let (centres, attributes) = clustered(&mut u, [d, classes, n], 20.0, (1.0, 0.0));
            let ids: Vec<u32> = (0..n as u32).collect();
            let set = LandmarkSet::new(&attributes, d, &ids).unwrap();
            let queries: Vec<Vec<f32>> = (0..300)
                .map(|i| {
                    let c = &centres[i % classes];
                    (0..d).map(|j| c[j] + 1.5 * u() - 0.25).collect()
                })
                .collect();
            check(&set, &queries);
        }
    }

    /// Duplicates (ties resolve to the lower index), one landmark, fewer landmarks than a
    /// leaf, a constant channel, huge and tiny magnitudes, and non-finite queries.
    #[test]
    fn tree_survives_the_extremes() {
        let d = 4;
        // Every landmark repeated three times, then a leaf's worth of exact copies.
        let base: Vec<f32> = (0..200)
            .flat_map(|i| [i as f32, 1.0, (i % 7) as f32, 5.0])
            .collect();
        let mut attributes = Vec::new();
        for _ in 0..3 {
            attributes.extend_from_slice(&base);
        }
        for _ in 0..40 {
            attributes.extend_from_slice(&[3.0, 1.0, 3.0, 5.0]);
        }
        let n = attributes.len() / d;
        let set = LandmarkSet::new(&attributes, d, &(0..n as u32).collect::<Vec<_>>()).unwrap();
        let queries: Vec<Vec<f32>> = (0..100)
            .map(|i| vec![i as f32 * 2.0 + 0.5, 1.0, (i % 7) as f32, 5.0])
            .chain([
                vec![3.0, 1.0, 3.0, 5.0],
                vec![f32::NAN; 4],
                vec![f32::INFINITY; 4],
            ])
            .collect();
        check(&set, &queries);

        let one = LandmarkSet::new(&[1.0, 2.0], 2, &[0]).unwrap();
        check(&one, &[vec![5.0, 5.0], vec![f32::NAN, 0.0]]);

        for scale in [1e-22f32, 1e-20, 1e-3, 1e18, 1e30] {
            let mut u = rng_values(scale.to_bits() as u64);
            let attributes: Vec<f32> = (0..500 * 3).map(|_| u() * scale).collect();
            let set = LandmarkSet::new(&attributes, 3, &(0..500u32).collect::<Vec<_>>()).unwrap();
            let queries: Vec<Vec<f32>> = (0..200)
                .map(|_| (0..3).map(|_| u() * scale).collect())
                .collect();
            check(&set, &queries);
        }
    }

    /// Rows that the loaders refuse but `LandmarkSet::new` takes: a NaN row among finite
    /// ones, and distances that overflow to +∞ beside a NaN one. The brute-force scan never
    /// answers NaN or +∞ unless nothing is finite, and then answers landmark 0.
    #[test]
    fn non_finite_rows_change_nothing_about_the_answer() {
        let mut rows = vec![f32::NAN];
        rows.extend((1..256).map(|i| i as f32));
        let set = LandmarkSet::new(&rows, 1, &(0..256u32).collect::<Vec<_>>()).unwrap();
        check(&set, &[vec![1.0], vec![200.5], vec![-3.0], vec![f32::NAN]]);
        for rows in [
            [f32::NAN, 0.0],
            [f32::INFINITY, 0.0],
            [f32::NEG_INFINITY, 1.0],
        ] {
            let set = LandmarkSet::new(&rows, 1, &[0, 1]).unwrap();
            check(
                &set,
                &[vec![1e20], vec![f32::INFINITY], vec![0.5], vec![-1e20]],
            );
        }
    }

    /// The landmarks under `node`, from its leaves.
    fn members(tree: &LandmarkTree, node: u32) -> Vec<u32> {
        let n = &tree.nodes[node as usize];
        if n.children[0] == 0 {
            let lanes = n.first_block as usize * super::LANES
                ..(n.first_block + n.block_count) as usize * super::LANES;
            return tree.ids[lanes]
                .iter()
                .copied()
                .filter(|&l| l != u32::MAX)
                .collect();
        }
        n.children.iter().flat_map(|&c| members(tree, c)).collect()
    }

    /// Every node's bound is at most the least computed distance of its landmarks, and close
    /// to it where a query lies far out on the line through the centre and the farthest
    /// member: a bound too large would pass the answer over, one too small passes nothing.
    #[test]
    fn node_bounds_are_below_every_members_distance_and_tight_far_away() {
        for scale in [1e-20f32, 1.0, 1e18] {
            let mut u = rng_values(7 + scale.to_bits() as u64);
            let d = 5;
            let attributes: Vec<f32> = (0..1_500 * d).map(|_| u() * scale).collect();
            let set = LandmarkSet::new(&attributes, d, &(0..1_500u32).collect::<Vec<_>>()).unwrap();
            let tree = LandmarkTree::build(&set);
            for node in 0..tree.nodes.len() as u32 {
                let ids = members(&tree, node);
                let c =
                    &tree.centres[node as usize * tree.stride..(node as usize + 1) * tree.stride];
                let far = *ids
                    .iter()
                    .max_by(|&&a, &&b| {
                        super::sq_dist(c, set.row(a as usize))
                            .total_cmp(&super::sq_dist(c, set.row(b as usize)))
                    })
                    .unwrap();
                for t in [1.001f32, 1.1, 2.0, 100.0] {
                    let q: Vec<f32> = c
                        .iter()
                        .zip(set.row(far as usize))
                        .map(|(&c, &f)| c + t * (f - c))
                        .collect();
                    let least = ids
                        .iter()
                        .map(|&l| super::sq_dist(&q, set.row(l as usize)) as f64)
                        .fold(f64::INFINITY, f64::min);
                    let bound = tree.bound(node, &q);
                    assert!(bound <= least, "scale {scale}, node {node}, t {t}");
                    // Near the bottom of the f32 range the underflow allowance τ is the bound;
                    // past its top the distance is +∞.
                    if t == 100.0 && least > 1e3 * tree.tiny && least < f64::from(f32::MAX) {
                        assert!(
                            bound > 0.5 * least,
                            "scale {scale}, node {node}: {bound} {least}"
                        );
                    }
                }
            }
        }
    }
}
