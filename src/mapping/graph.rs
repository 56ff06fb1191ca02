//! The landmark kNN graph the cell search and the searched level maps walk on.

use super::{sq_dist, LandmarkSet};
use rayon::prelude::*;

/// Exact k-nearest-neighbour lists between landmarks (self excluded, nearest first).
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkGraph {
    k: usize,
    rows: usize,
    /// L × k, row `l` lists landmark `l`'s neighbours.
    neighbours: Vec<u32>,
}

impl LandmarkGraph {
    /// A graph from its parts (as [`Self::as_slice`] and [`Self::k`] give them): `rows`
    /// lists of `k` neighbours. Refuses lengths that disagree and neighbours past `rows`.
    pub fn from_parts(k: usize, rows: usize, neighbours: Vec<u32>) -> Result<Self, String> {
        if rows.checked_mul(k) != Some(neighbours.len()) {
            return Err(format!(
                "{} neighbours for {rows} rows of {k}",
                neighbours.len()
            ));
        }
        if let Some(&bad) = neighbours.iter().find(|&&n| n as usize >= rows) {
            return Err(format!("neighbour {bad} of a graph of {rows} rows"));
        }
        Ok(Self {
            k,
            rows,
            neighbours,
        })
    }

    /// The exact graph with `k` neighbours per landmark (fewer when the level has ≤ k
    /// landmarks), by parallel brute force.
    pub fn exact(landmarks: &LandmarkSet, k: usize) -> Self {
        let k = k.min(landmarks.len() - 1);
        let neighbours = (0..landmarks.len())
            .into_par_iter()
            .flat_map_iter(|l| landmarks.k_nearest(landmarks.row(l), k, Some(l as u32)))
            .collect();
        Self {
            k,
            rows: landmarks.len(),
            neighbours,
        }
    }

    /// A graph better suited to greedy search than the plain kNN graph: from each landmark's
    /// `candidates` exact nearest neighbours keep, nearest first, those not closer to an
    /// already kept neighbour than to the landmark itself (the relative-neighbourhood rule of
    /// HNSW's and NSG's neighbour selection), so the lists point in diverse directions; fill
    /// the rest of the `k` slots with the nearest ones the rule dropped.
    pub fn diversified(landmarks: &LandmarkSet, k: usize, candidates: usize) -> Self {
        let k = k.min(landmarks.len() - 1);
        let candidates = candidates.max(k).min(landmarks.len() - 1);
        let neighbours = (0..landmarks.len())
            .into_par_iter()
            .flat_map_iter(|l| {
                let near = landmarks.k_nearest(landmarks.row(l), candidates, Some(l as u32));
                diversify(landmarks, l, &near, k)
            })
            .collect();
        Self {
            k,
            rows: landmarks.len(),
            neighbours,
        }
    }

    /// A graph of `k` neighbours per landmark given as rows back to back (L × `k`).
    pub(super) fn from_rows(k: usize, neighbours: Vec<u32>) -> Self {
        Self {
            k,
            rows: neighbours.len().checked_div(k).unwrap_or(0),
            neighbours,
        }
    }

    /// The plain graph (`k` nearest) and the diversified one (`search_k` of the candidates)
    /// from approximate candidate lists `candidates` (L × `c`, nearest first, self excluded),
    /// for levels too large for brute force.
    pub fn from_candidates(
        landmarks: &LandmarkSet,
        candidates: &[u32],
        c: usize,
        k: usize,
        search_k: usize,
    ) -> (Self, Self) {
        let rows = landmarks.len();
        let search_k = search_k.min(c);
        let diverse = (0..rows)
            .into_par_iter()
            .flat_map_iter(|l| diversify(landmarks, l, &candidates[l * c..(l + 1) * c], search_k))
            .collect();
        (
            Self::nearest_of(candidates, c, k),
            Self {
                k: search_k,
                rows,
                neighbours: diverse,
            },
        )
    }

    /// The first `k` of each of the candidate lists `candidates` (rows of `c`, nearest first).
    pub fn nearest_of(candidates: &[u32], c: usize, k: usize) -> Self {
        let k = k.min(c);
        let c = c.max(1);
        Self {
            k,
            rows: candidates.len() / c,
            neighbours: candidates
                .chunks_exact(c)
                .flat_map(|row| row[..k].iter().copied())
                .collect(),
        }
    }

    /// Neighbours per landmark.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Number of landmarks.
    pub fn len(&self) -> usize {
        self.rows
    }

    /// True when the graph has no rows.
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// Landmark `l`'s neighbours, nearest first.
    #[inline(always)]
    pub fn neighbours(&self, l: usize) -> &[u32] {
        &self.neighbours[l * self.k..(l + 1) * self.k]
    }

    /// All lists back to back (L × k), as a GPU buffer wants them.
    pub fn as_slice(&self) -> &[u32] {
        &self.neighbours
    }
}

/// From `near` (landmark `l`'s nearest landmarks, nearest first) keep those not closer to an
/// already kept one than to `l` itself, then fill the `k` slots with the nearest dropped ones.
pub(super) fn diversify(landmarks: &LandmarkSet, l: usize, near: &[u32], k: usize) -> Vec<u32> {
    let mut kept: Vec<u32> = Vec::with_capacity(k);
    let mut dropped: Vec<u32> = Vec::new();
    for &c in near {
        if kept.len() == k {
            break;
        }
        let dc = sq_dist(landmarks.row(l), landmarks.row(c as usize));
        let blocked = kept
            .iter()
            .any(|&s| sq_dist(landmarks.row(s as usize), landmarks.row(c as usize)) < dc);
        if blocked {
            dropped.push(c);
        } else {
            kept.push(c);
        }
    }
    let fill = k - kept.len();
    kept.extend(dropped.into_iter().take(fill));
    kept
}

/// Rows [`nearest_gathered`] asks for ahead of the one it measures.
const GATHER_PREFETCH: usize = 8;

/// The `c` landmarks of `gathered` nearest to landmark `l` (not `l` itself), nearest first,
/// ties by index; a short list repeats its last entry (`fallback` when it has none).
pub(super) fn nearest_gathered(
    landmarks: &LandmarkSet,
    l: usize,
    mut gathered: Vec<u32>,
    c: usize,
    fallback: u32,
) -> Vec<u32> {
    gathered.retain(|&m| m as usize != l);
    gathered.sort_unstable();
    gathered.dedup();
    let row = landmarks.row(l);
    // The gathered rows are scattered over the level (114 MB of rows at the thesis size's
    // level 1), so each is asked for a few rows ahead of its distance: level 1's landmark
    // graphs took 45.0 / 39.9 s with it against 51.9 / 55.5 s without, alternated.
    for &m in gathered.iter().take(GATHER_PREFETCH) {
        landmarks.prefetch_row(m as usize);
    }
    let mut ranked: Vec<(f32, u32)> = Vec::with_capacity(gathered.len());
    for (i, &m) in gathered.iter().enumerate() {
        if let Some(&ahead) = gathered.get(i + GATHER_PREFETCH) {
            landmarks.prefetch_row(ahead as usize);
        }
        ranked.push((sq_dist(row, landmarks.row(m as usize)), m));
    }
    let order = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    // The c first by (distance, index) are unique (the indices are distinct), so selecting
    // them before sorting gives the same list as sorting everything: at the thesis size's
    // level 1 a landmark gathers 464 distinct candidates for c = 128.
    if ranked.len() > c && c > 0 {
        ranked.select_nth_unstable_by(c - 1, order);
        ranked.truncate(c);
    }
    ranked.sort_unstable_by(order);
    ranked.truncate(c);
    let mut out: Vec<u32> = ranked.into_iter().map(|e| e.1).collect();
    let last = out.last().copied().unwrap_or(fallback);
    out.resize(c, last);
    out
}
