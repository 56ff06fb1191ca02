//! Cell verdicts over the tree: whether every sample a trilinear cell can hold has, as the
//! exact backend computes it, its nearest landmark in one class of landmarks (landmarks that
//! colour a sample identically under the transfer function). A cell so settled needs no
//! interpolation and no search: its samples take that class's colour, and a transparent class
//! makes it empty space.
//!
//! # Why a settled cell's samples get the exact backend's colour
//!
//! Let `v₁…v_k` be the cell's inside corner rows and `h` any landmark (the ray's previous
//! answer). A sample is a convex combination `x` of the corners, computed in f32 as `x̃` within
//! `δ = 128u·maxᵢ‖vᵢ‖` of it (`u = 2⁻²⁴`; the bound [`super::super::cell_exact`] derives). The
//! computed squared distance `ŝ` is within a relative `γ < ε` of the true square `S`, and
//! gradual underflow moves it by less than `τ` either way (module [`super`]):
//! `(1 − ε)S − τ ≤ ŝ ≤ (1 + ε)S + τ`. The exact backend answers with the least computed
//! distance, so a landmark `o` with `ŝ(x̃, o) > ŝ(x̃, h)` is not its answer, and that holds
//! when `S(x̃, o) − S(x̃, h) > ε(S(x̃, o) + S(x̃, h)) + 2τ`.
//!
//! **Corner test.** `f(y) = |y − o|² − |y − h|² = 2y·(h − o) + |o|² − |h|²` is linear, so over
//! the hull it is least at a corner, and `f(x̃) = f(x) + 2(x̃ − x)·(h − o) ≥ minᵢ f(vᵢ) −
//! 2δ|h − o|`. With `A_o = maxᵢ |vᵢ − o|` and `A_h = maxᵢ |vᵢ − h|` (a convex function is
//! largest at a corner), `S(x̃, o) ≤ (A_o + δ)²`, `S(x̃, h) ≤ (A_h + δ)²` and
//! `|h − o| ≤ A_h + A_o`. So `o` is never the answer in the cell when
//!
//! `minᵢ (|vᵢ − o|² − |vᵢ − h|²) > M(A_o) := 2δ(A_h + A_o) + ε((A_o + δ)² + (A_h + δ)²) + 2τ`.
//!
//! The hint's corner distances are measured in f64; a landmark's come from the f32 kernel
//! ([`super::super::block_distances`]) and are bounded both ways by the relation above; a
//! node `B(z, R)` bounds its members' through `|vᵢ − z| ± R`.
//!
//! **Ball test** (the cheap first filter). With `c̃` the corners' f32 mean and
//! `ρ = maxᵢ |vᵢ − c̃| + δ`, every `x̃` lies within `ρ` of `c̃`, `S(x̃, h) ≤ U² ` with
//! `U = |c̃ − h| + ρ`, and `S(x̃, o) ≥ (|c̃ − o| − ρ)²`; so every `o` with
//! `|c̃ − o| > ρ + √((U²(1 + ε) + 2τ)/(1 − ε))` loses to `h`. Only what the ball test leaves
//! goes through the corner test.
//!
//! The verdict holds when every landmark *outside* `h`'s class passes one of the tests: then
//! every sample's answer is in `h`'s class and takes its colour, bit for bit. A NaN bounds
//! nothing, an overflowed distance counts as `f32::MAX`, and any non-finite quantity of the
//! verdict itself makes it fail: a failed verdict only means the cell's samples are searched.
//!
//! # Cost
//!
//! Per TF, [`LandmarkTree::classes`] is one pass over the landmarks and nodes. Per verdict:
//! the corners' distances to the hint (`O(8D)`), then the nodes near the cell whose class is
//! not `h`'s, one distance per node and eight more when the ball test does not clear it; it
//! stops at the first landmark of another class that passes neither test. Inside a region of
//! one colour, or of empty space, it passes over whole subtrees at once.

use super::{LandmarkTree, Node, MAX_DEPTH};
use crate::mapping::{block_distances, sq_dist, LandmarkSet, LANES};

/// A node or lane holding landmarks of more than one class (or a padding lane).
const MIXED: u32 = u32::MAX;

/// Per landmark its class, and per node of one [`LandmarkTree`] the class all its landmarks
/// share ([`MIXED`] when they differ): what [`LandmarkTree::settles`] reads.
#[derive(Debug, Clone)]
pub struct TreeClasses {
    landmark: Vec<u32>,
    /// Per lane of the tree's blocks.
    lane: Vec<u32>,
    /// Per node.
    node: Vec<u32>,
}

impl TreeClasses {
    /// The class of landmark `l` ([`MIXED`] past the end).
    pub fn of(&self, l: u32) -> u32 {
        self.landmark.get(l as usize).copied().unwrap_or(MIXED)
    }
}

impl LandmarkTree {
    /// The classes `class_of` (one per landmark, below `u32::MAX`) summarised over this
    /// tree's nodes. A landmark past the end of `class_of` is in a class of its own.
    pub fn classes(&self, class_of: &[u32]) -> TreeClasses {
        let landmark: Vec<u32> = (0..self.landmarks)
            .map(|l| class_of.get(l).copied().unwrap_or(MIXED))
            .collect();
        let lane: Vec<u32> = self
            .ids
            .iter()
            .map(|&id| landmark.get(id as usize).copied().unwrap_or(MIXED))
            .collect();
        let mut node = vec![MIXED; self.nodes.len()];
        // Children come after their parent (the build pushes the parent first).
        for i in (0..self.nodes.len()).rev() {
            let n = &self.nodes[i];
            node[i] = if n.children[0] == 0 {
                let first = n.first_block as usize * LANES;
                let mut members = (first..first + n.block_count as usize * LANES)
                    .filter(|&k| self.ids[k] != u32::MAX)
                    .map(|k| lane[k]);
                match members.next() {
                    Some(c) if members.all(|x| x == c) => c,
                    _ => MIXED,
                }
            } else {
                let [a, b] = n.children.map(|c| node[c as usize]);
                if a == b {
                    a
                } else {
                    MIXED
                }
            };
        }
        TreeClasses {
            landmark,
            lane,
            node,
        }
    }

    /// Whether every sample the renderer can interpolate from `corners` (a cell's distinct
    /// inside corner rows, at most 8, `D` values each) has its exact nearest landmark in
    /// `hint`'s class (module documentation). `scratch` holds at least nine padded rows.
    pub fn settles(
        &self,
        set: &LandmarkSet,
        classes: &TreeClasses,
        corners: &[&[f32]],
        hint: u32,
        scratch: &mut [f32],
    ) -> bool {
        let class = classes.of(hint);
        // Classes, landmarks and corners that do not belong to this tree settle nothing.
        let foreign = classes.node.len() != self.nodes.len()
            || classes.landmark.len() != self.landmarks
            || set.len() != self.landmarks
            || set.stride() != self.stride
            || corners.iter().any(|v| v.len() < set.channels());
        if foreign || class == MIXED || corners.is_empty() || corners.len() > 8 {
            return false;
        }
        if classes.node[0] == class {
            return true;
        }
        if scratch.len() < 9 * self.stride {
            return false;
        }
        let Some(cell) = self.cell_bounds(set, corners, hint, scratch) else {
            return false;
        };
        self.none_other_within(classes, &cell, class)
    }

    /// Fills `scratch` with the corners' f32 mean, then the corners, as padded rows, and
    /// measures what both tests need; `None` when anything is not finite.
    fn cell_bounds<'s>(
        &self,
        set: &LandmarkSet,
        corners: &[&[f32]],
        hint: u32,
        scratch: &'s mut [f32],
    ) -> Option<CellBounds<'s>> {
        let (d, s, k) = (set.channels(), self.stride, corners.len());
        let scratch = &mut scratch[..(k + 1) * s];
        scratch.fill(0.0);
        for (j, v) in corners.iter().enumerate() {
            scratch[(j + 1) * s..(j + 1) * s + d].copy_from_slice(&v[..d]);
        }
        for j in 0..d {
            let mean = corners.iter().map(|v| v[j] as f64).sum::<f64>() / k as f64;
            scratch[j] = mean as f32;
        }
        let scratch: &'s [f32] = scratch;
        let (centre, rows) = scratch.split_at(s);
        let h = &set.row(hint as usize)[..d];
        let mut hint_squares = [0.0f64; 8];
        let (mut radius, mut norm) = (0.0f64, 0.0f64);
        for (j, v) in rows.chunks_exact(s).enumerate() {
            // f64 sums of D squares of exact f32 differences: far below a relative 10⁻¹⁰.
            hint_squares[j] = square64(&v[..d], h) * (1.0 + 1e-10);
            radius = radius.max(square64(&v[..d], &centre[..d]).sqrt());
            norm = norm.max(
                v[..d]
                    .iter()
                    .map(|&x| x as f64 * x as f64)
                    .sum::<f64>()
                    .sqrt(),
            );
        }
        let delta = 128.0 * (f32::EPSILON as f64 / 2.0) * norm;
        let rho = (radius * (1.0 + 1e-10)) + delta;
        let u = (square64(h, &centre[..d]).sqrt() * (1.0 + 1e-10)) + rho;
        // Above the hint's computed squared distance from any sample (underflow included).
        let hint_square = u * u * (1.0 + self.eps) + self.tiny;
        let far = hint_squares[..k]
            .iter()
            .fold(0.0f64, |m, &x| m.max(x))
            .sqrt();
        let ball_reach =
            (rho + ((hint_square + self.tiny) / (1.0 - self.eps)).sqrt()) * (1.0 + 1e-10);
        // (hint_square holds one τ already: the reach is ρ + √((U²(1 + ε) + 2τ)/(1 − ε)).)
        let finite = hint_square < f32::MAX as f64
            && ball_reach.is_finite()
            && far.is_finite()
            && centre.iter().all(|c| c.is_finite());
        finite.then_some(CellBounds {
            centre,
            rows,
            hint_squares,
            hint_far: far,
            delta,
            ball_reach,
        })
    }

    /// Lower bound on the true distance between two padded rows whose computed squared
    /// distance is `s`; 0 for a NaN.
    #[inline(always)]
    fn true_distance_below(&self, s: f32) -> f64 {
        if s.is_nan() {
            return 0.0;
        }
        ((s.min(f32::MAX) as f64 - self.tiny).max(0.0) * (1.0 - self.eps)).sqrt()
    }

    /// Upper bound on the true distance between two padded rows whose computed squared
    /// distance is `s`; +∞ for a NaN or an overflow.
    #[inline(always)]
    fn true_distance_above(&self, s: f32) -> f64 {
        if !s.is_finite() {
            return f64::INFINITY;
        }
        ((s as f64 + self.tiny) / (1.0 - self.eps)).sqrt()
    }

    /// The corner test of the module documentation, from per-corner bounds on a landmark's
    /// (or a node's members') distances: `below[i]` under `|vᵢ − o|`, `above` over `A_o`.
    #[inline(always)]
    fn corner_test(&self, cell: &CellBounds<'_>, below: &[f64], above: f64) -> bool {
        let (a_h, dl) = (cell.hint_far, cell.delta);
        let margin = 2.0 * dl * (a_h + above)
            + self.eps * ((above + dl) * (above + dl) + (a_h + dl) * (a_h + dl))
            + 2.0 * self.tiny;
        let least = below
            .iter()
            .zip(&cell.hint_squares)
            .map(|(&b, &h)| b * b - h)
            // A NaN term bounds nothing (`f64::min` would drop it).
            .map(|f| if f.is_nan() { f64::NEG_INFINITY } else { f })
            .fold(f64::INFINITY, f64::min);
        least > margin * (1.0 + 1e-10)
    }

    /// Whether every landmark outside `class` passes the ball or the corner test for `cell`.
    fn none_other_within(&self, classes: &TreeClasses, cell: &CellBounds<'_>, class: u32) -> bool {
        let s = self.stride;
        let centre_of = |x: u32| &self.centres[x as usize * s..(x as usize + 1) * s];
        let mut stack = [0u32; MAX_DEPTH];
        let mut pending = 1;
        while pending > 0 {
            pending -= 1;
            let node = stack[pending];
            if classes.node[node as usize] == class {
                continue;
            }
            let n: &Node = &self.nodes[node as usize];
            let z = centre_of(node);
            if self.true_distance_below(sq_dist(cell.centre, z)) - n.radius > cell.ball_reach {
                continue;
            }
            let mut below = [0.0f64; 8];
            let mut above = 0.0f64;
            for (b, v) in below.iter_mut().zip(cell.rows.chunks_exact(s)) {
                let d = sq_dist(v, z);
                *b = (self.true_distance_below(d) - n.radius).max(0.0);
                above = above.max(self.true_distance_above(d) + n.radius);
            }
            let k = cell.rows.len() / s;
            if self.corner_test(cell, &below[..k], above) {
                continue;
            }
            if n.children[0] == 0 {
                if !self.leaf_clear(classes, n, cell, class) {
                    return false;
                }
                continue;
            }
            // The children are pushed nearer last, so popped first: a landmark of another
            // class that passes neither test, which ends the search, is most likely there.
            let [a, b] = n.children;
            let (near, far) =
                if sq_dist(cell.centre, centre_of(a)) <= sq_dist(cell.centre, centre_of(b)) {
                    (a, b)
                } else {
                    (b, a)
                };
            stack[pending] = far;
            stack[pending + 1] = near;
            pending += 2;
        }
        true
    }

    /// Whether every landmark of leaf `n` outside `class` passes the ball or the corner test.
    #[inline(always)]
    fn leaf_clear(
        &self,
        classes: &TreeClasses,
        n: &Node,
        cell: &CellBounds<'_>,
        class: u32,
    ) -> bool {
        let s = self.stride;
        let k = cell.rows.len() / s;
        let first = n.first_block as usize;
        for b in first..first + n.block_count as usize {
            let block = &self.blocks[b * s..(b + 1) * s];
            let d = block_distances(block, cell.centre);
            let mut needs = [false; LANES];
            let mut any = false;
            for (lane, &dl) in d.iter().enumerate() {
                let at = b * LANES + lane;
                needs[lane] = self.ids[at] != u32::MAX
                    && classes.lane[at] != class
                    && self.true_distance_below(dl) <= cell.ball_reach;
                any |= needs[lane];
            }
            if !any {
                continue;
            }
            let mut corner = [[0.0f32; LANES]; 8];
            for (c, v) in corner.iter_mut().zip(cell.rows.chunks_exact(s)) {
                *c = block_distances(block, v);
            }
            for lane in (0..LANES).filter(|&l| needs[l]) {
                let mut below = [0.0f64; 8];
                let mut above = 0.0f64;
                for (b, c) in below.iter_mut().zip(&corner[..k]) {
                    *b = self.true_distance_below(c[lane]);
                    above = above.max(self.true_distance_above(c[lane]));
                }
                if !self.corner_test(cell, &below[..k], above) {
                    return false;
                }
            }
        }
        true
    }
}

/// What both tests need of one cell and hint (module documentation).
struct CellBounds<'s> {
    /// `c̃`, padded.
    centre: &'s [f32],
    /// The `k` corners, padded, back to back.
    rows: &'s [f32],
    /// `|vᵢ − h|²` (f64, rounded up).
    hint_squares: [f64; 8],
    /// `A_h`.
    hint_far: f64,
    /// `δ`.
    delta: f64,
    /// The ball test's reach around `c̃`.
    ball_reach: f64,
}

/// `|a − b|²` in f64 over the shorter length.
fn square64(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64) * (x as f64 - y as f64))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::super::tests::{clustered, rng_values as uniform};
    use super::{TreeClasses, MIXED};
    use crate::mapping::{LandmarkSet, LandmarkTree};

    /// The renderer's f32 interpolation of `corners` with weights `w` (summing to 1).
    fn combine(corners: &[Vec<f32>], w: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0f32; corners[0].len()];
        for (v, &wi) in corners.iter().zip(w) {
            for (o, &x) in out.iter_mut().zip(v) {
                *o += wi * x;
            }
        }
        out
    }

    /// The verdict on `corners` with `hint`; when it settles, the brute-force answer of the
    /// corners, the edge midpoints and random trilinear points is in `hint`'s class.
    fn judge(
        set: &LandmarkSet,
        tree: &LandmarkTree,
        classes: &TreeClasses,
        corners: &[Vec<f32>],
        hint: u32,
        u: &mut impl FnMut() -> f32,
    ) -> bool {
        let slices: Vec<&[f32]> = corners.iter().map(|v| v.as_slice()).collect();
        let mut scratch = vec![0.0f32; 9 * set.stride()];
        let settled = tree.settles(set, classes, &slices, hint, &mut scratch);
        if settled {
            let k = corners.len();
            let mut weights: Vec<Vec<f32>> = (0..k)
                .map(|i| (0..k).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
                .collect();
            for i in 0..k {
                for j in i + 1..k {
                    weights.push(
                        (0..k)
                            .map(|l| if l == i || l == j { 0.5 } else { 0.0 })
                            .collect(),
                    );
                }
            }
            for _ in 0..64 {
                let [fx, fy, fz] = [u(), u(), u()];
                // Trilinear weights of the eight corners (the first k used, renormalised).
                let w: Vec<f32> = (0..8)
                    .map(|c| {
                        let pick = |f: f32, bit: usize| if c >> bit & 1 == 1 { f } else { 1.0 - f };
                        pick(fx, 0) * pick(fy, 1) * pick(fz, 2)
                    })
                    .collect();
                let total: f32 = w[..k].iter().sum();
                weights.push(w[..k].iter().map(|x| x / total).collect());
            }
            let mut padded = vec![0.0f32; set.stride()];
            for w in &weights {
                set.pad_into(&combine(corners, w), &mut padded);
                let (answer, _) = set.nearest(&padded);
                assert_eq!(
                    classes.of(answer),
                    classes.of(hint),
                    "settled in the class of {hint}, but {answer} answers at weights {w:?}"
                );
            }
        }
        settled
    }

    /// Clusters in 3 and 26 channels, two clusters to a class: cells inside a cluster are
    /// settled (most of them), cells across clusters are not wrongly, and every settled cell
    /// holds only answers of its hint's class.
    #[test]
    fn settled_cells_hold_only_answers_of_the_hints_class() {
        // (channels, clusters, scale, offset): 10⁴ makes the interpolation's rounding (δ)
        // large beside the clusters' spread; 10⁻¹⁹ brings squares near f32's underflow.
        let cases = [
            (3usize, 12usize, 1.0f32, 0.0f32),
            (26, 6, 1.0, 0.0),
            (3, 12, 1e18, 0.0),
            (3, 12, 1e-19, 0.0),
            (3, 12, 1.0, 1e4),
        ];
        for (d, clusters, scale, offset) in cases {
            let mut u = uniform(d as u64 * 7 + clusters as u64);
            let n = 1_500;
            let (centres, rows) = clustered(&mut u, [d, clusters, n], 40.0, (scale, offset));
            let set = LandmarkSet::new(&rows, d, &(0..n as u32).collect::<Vec<_>>()).unwrap();
            let tree = LandmarkTree::build(&set);
            let class_of: Vec<u32> = (0..n).map(|i| ((i % clusters) / 2) as u32).collect();
            let classes = tree.classes(&class_of);
            let (mut inside, mut settled_inside, mut across) = (0, 0, 0);
            for t in 0..300 {
                let a = t % clusters;
                let b = (t / clusters + a + 1) % clusters;
                // Inside cluster a, or spread from a towards b.
                let spread = t % 3 == 0;
                let corners: Vec<Vec<f32>> = (0..8)
                    .map(|c| {
                        (0..d)
                            .map(|j| {
                                let towards = if spread && c % 2 == 1 {
                                    centres[b][j] - centres[a][j]
                                } else {
                                    0.0
                                };
                                (centres[a][j] + 0.5 + 0.3 * (u() - 0.5) + u() * towards) * scale
                                    + offset
                            })
                            .collect()
                    })
                    .collect();
                let hint = (a + clusters * (t % 50)) as u32;
                let settled = judge(&set, &tree, &classes, &corners, hint, &mut u);
                if spread {
                    across += settled as usize;
                } else {
                    inside += 1;
                    settled_inside += settled as usize;
                }
            }
            assert!(
                settled_inside * 2 > inside,
                "d {d}, scale {scale}, offset {offset}: {settled_inside} of {inside} cells inside a cluster settled"
            );
            eprintln!(
                "d {d}, scale {scale}, offset {offset}: inside {settled_inside}/{inside}, across {across}/100"
            );
        }
    }

    /// A node's class is its members' when they share one, and mixed otherwise.
    #[test]
    fn node_classes_are_their_members_class() {
        let mut u = uniform(5);
        let n = 3_000;
        let rows: Vec<f32> = (0..n * 2).map(|_| u() * 10.0).collect();
        let set = LandmarkSet::new(&rows, 2, &(0..n as u32).collect::<Vec<_>>()).unwrap();
        let tree = LandmarkTree::build(&set);
        // Class by the first coordinate's band: nodes split along the spread come out uniform.
        let class_of: Vec<u32> = (0..n).map(|i| (rows[2 * i] / 2.5) as u32).collect();
        let classes = tree.classes(&class_of);
        let mut uniform_nodes = 0;
        for (i, node) in tree.nodes.iter().enumerate() {
            let mut members = Vec::new();
            let mut stack = vec![i];
            while let Some(x) = stack.pop() {
                let m = &tree.nodes[x];
                if m.children[0] == 0 {
                    let first = m.first_block as usize * 8;
                    members.extend(
                        tree.ids[first..first + m.block_count as usize * 8]
                            .iter()
                            .filter(|&&id| id != u32::MAX)
                            .map(|&id| class_of[id as usize]),
                    );
                } else {
                    stack.extend(m.children.map(|c| c as usize));
                }
            }
            let want = if members.iter().all(|&c| c == members[0]) {
                members[0]
            } else {
                MIXED
            };
            assert_eq!(classes.node[i], want, "node {i} ({node:?})");
            uniform_nodes += (want != MIXED) as usize;
        }
        assert!(uniform_nodes > 0);
        assert_eq!(classes.node[0], MIXED);
        assert_eq!(tree.classes(&vec![3; n]).node[0], 3);
    }

    /// Ties between classes, one landmark, one class, non-finite corners and a hint past the
    /// end: a verdict that settles is right, and the doubtful ones do not settle.
    #[test]
    fn verdicts_survive_the_extremes() {
        let mut u = uniform(11);
        // Landmarks 0 and 1 at the same place in different classes: the tie goes to 0, but
        // no verdict may rely on it.
        let rows = [0.0f32, 0.0, 0.0, 0.0, 10.0, 10.0];
        let set = LandmarkSet::new(&rows, 2, &[0, 1, 2]).unwrap();
        let tree = LandmarkTree::build(&set);
        let cell: Vec<Vec<f32>> = (0..8).map(|c| vec![0.1 + 0.01 * c as f32, 0.1]).collect();
        let split = tree.classes(&[0, 1, 2]);
        for hint in [0, 1] {
            assert!(
                !judge(&set, &tree, &split, &cell, hint, &mut u),
                "hint {hint}"
            );
        }
        // Landmarks 0 and 2 apart, bisector at 1: a cell up to 0.999 settles in 0's class, one
        // that reaches the bisector does not (the margin is strict), and none in 1's class.
        let pair = LandmarkSet::new(&[0.0, 0.0, 2.0, 0.0], 2, &[0, 1]).unwrap();
        let pair_tree = LandmarkTree::build(&pair);
        let pair_classes = pair_tree.classes(&[0, 1]);
        let span = |hi: f32| -> Vec<Vec<f32>> {
            (0..8)
                .map(|c| vec![if c % 2 == 0 { 0.9 } else { hi }, 0.0])
                .collect()
        };
        assert!(judge(
            &pair,
            &pair_tree,
            &pair_classes,
            &span(0.999),
            0,
            &mut u
        ));
        assert!(!judge(
            &pair,
            &pair_tree,
            &pair_classes,
            &span(1.0),
            0,
            &mut u
        ));
        assert!(!judge(
            &pair,
            &pair_tree,
            &pair_classes,
            &span(0.999),
            1,
            &mut u
        ));
        // Classes of another tree settle nothing.
        assert!(!judge(&pair, &pair_tree, &split, &span(0.999), 0, &mut u));
        let shared = tree.classes(&[0, 0, 2]);
        assert!(judge(&set, &tree, &shared, &cell, 1, &mut u));
        assert!(
            !judge(&set, &tree, &shared, &cell, 7, &mut u),
            "hint past the end"
        );
        let mut bad = cell.clone();
        bad[3][1] = f32::NAN;
        assert!(!judge(&set, &tree, &shared, &bad, 1, &mut u), "NaN corner");
        bad[3][1] = f32::INFINITY;
        assert!(
            !judge(&set, &tree, &shared, &bad, 1, &mut u),
            "infinite corner"
        );
        // Every landmark in one class: settled at once, whatever the cell.
        let one = tree.classes(&[4, 4, 4]);
        assert!(judge(&set, &tree, &one, &bad, 2, &mut u));
        let single = LandmarkSet::new(&[1.0, 2.0], 2, &[0]).unwrap();
        let single_tree = LandmarkTree::build(&single);
        assert!(judge(
            &single,
            &single_tree,
            &single_tree.classes(&[0]),
            &cell,
            0,
            &mut u
        ));
        // Tiny magnitudes, squares below f32's normal range: only soundness is asked.
        for scale in [1e-22f32, 1e-3] {
            let rows: Vec<f32> = (0..600).map(|_| u() * scale).collect();
            let set = LandmarkSet::new(&rows, 3, &(0..200u32).collect::<Vec<_>>()).unwrap();
            let tree = LandmarkTree::build(&set);
            let classes = tree.classes(&(0..200).map(|i| (i % 3) as u32).collect::<Vec<_>>());
            for t in 0..50 {
                let corners: Vec<Vec<f32>> = (0..8)
                    .map(|_| (0..3).map(|_| u() * scale).collect())
                    .collect();
                judge(&set, &tree, &classes, &corners, t, &mut u);
            }
        }
    }
}
