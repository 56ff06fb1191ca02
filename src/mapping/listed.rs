//! Level maps from the voxels' own kNN lists: the scale-0 graph the hierarchy was built on
//! (and keeps in its cache file) already names, for every voxel, its k nearest voxels in
//! attribute space, and a fine level's landmarks are among them.
//!
//! Why a list answers exactly: if voxel v's list (its k nearest voxels, exact) holds a
//! landmark at all, the nearest landmark in the list is v's nearest landmark, because any
//! landmark nearer than it is nearer than the list's last entry and so is in the list too.
//! The lists are approximate (the hierarchy measures their recall), so a listed answer can
//! miss; a pass over the answers of the voxel's grid neighbours and a graph search where a
//! list holds no landmark mend most of it (the maps are checked against brute force on a
//! sample, as the searched maps are).
//!
//! With L landmarks among n voxels a list holds k·L/n of them on average: about 14 on the
//! thesis-size phantom's level 1 (k = 90), 2.4 on its level 2. The lists give the landmark
//! graphs only where nearly every voxel's list holds one ([`lists_pay`]). Below that, down to
//! [`TWO_HOPS_FROM`], they still answer the voxels: a voxel whose list holds no landmark takes
//! the nearest of those its listed voxels' lists hold ([`two_hops_pay`]); that is not exact
//! even for exact lists, so these answers face the same sampled check.

use super::brute::{nearest_of_listed, MAP_CHUNK};
use super::graph::{diversify, nearest_gathered};
use super::{sq_dist, LandmarkSet};
use crate::dr::knn::KnnGraph;
use crate::dr::progress::{NoProgress, Progress};
use crate::volume::{Foreground, Volume};
use rayon::prelude::*;

/// Rows whose listed landmarks [`listed_voxel_map`] asks for together before measuring them.
const LISTED_GROUP: usize = 4;

/// A row that holds no landmark, or whose list holds none.
pub(super) const NONE: u32 = u32::MAX;

/// Listed landmarks whose own lists join a landmark's candidates ([`listed_candidates`]).
/// On the 64³ phantom's level 1 (42,281 landmarks; a landmark's list holds 62 of them) 4 / 8 /
/// 16 members gathered 228 / 366 / 594 distinct candidates, for a graph recall of 0.73 / 0.83
/// / 0.92 in 1.5 / 1.9 / 6.9 s; the voxels agreed with brute force on 0.9983 / 0.9986 /
/// 0.9988 of voxels and the cell centres on 0.9785 / 0.9801 / 0.9808 (one more local join
/// after 8: recall 0.89, cells 0.9803, 2.4 s more).
const LIST_JOIN_MEMBERS: usize = 8;

/// Landmarks a voxel's list holds on average from which the lists are used: the chance that
/// a list of a uniformly spread level holds none is then about e⁻⁸ (0.03 %).
pub const LISTED_FROM: f64 = 8.0;

/// Landmarks a voxel's list holds on average from which the lists two hops deep answer the
/// voxels whose own lists hold none (below [`LISTED_FROM`]; the landmark graphs are then
/// NN-descent's). Two hops reach about k² rows. Measured on the 64³ phantom (k = 90), by
/// `examples/two_hop_probe`: level 2 (2.86 per list) left 6.85 % of voxels without a listed
/// landmark, two hops none, agreeing with brute force on 0.9995 of sampled voxels (one hop
/// 0.9997 of those it answers); level 3 (0.51 per list) left 27.1 %, two hops 0.07 %, at
/// 0.9978. A short graph descent from the answers then mends most of the rest (see
/// `maps::DEEP_BEAM`).
pub const TWO_HOPS_FROM: f64 = 0.25;

/// Share of sampled voxels whose listed answer must equal brute force's for the lists to be
/// used: about the lowest the NN-descent search gave on the phantoms (0.9925 of sampled voxels
/// at 96³ level 1; 0.9973 at 64³, 0.9961 on MNI152 at half resolution), so that the lists
/// are used only where they do about as well. The answered voxels agreed on all 1,000
/// samples of MNI152 (its loss came from the graph: [`LISTS_MIN_RECALL`]); the check refuses
/// lists that are not the voxels' nearest neighbours (tested with each row's next rows).
pub const LISTS_MIN_AGREEMENT: f64 = 0.993;

/// Recall (of the 128 nearest landmarks, sampled) below which the landmark graph from the
/// lists is replaced by an NN-descent graph, which the searches (voxels whose lists hold no
/// landmark, cell centres) then run on. Measured recalls: 0.834 (64³ phantom, level 1),
/// 0.814 (96³), 0.765 (thesis size), but 0.397 on MNI152 at half resolution (3 smooth
/// channels: a list spans so small a neighbourhood that its landmarks' lists do not reach
/// the landmark's other neighbours), where the searches on it gave 0.9891 of voxels and 0.9189
/// of cell centres against 0.9961 and 0.9787 on the NN-descent graph.
pub const LISTS_MIN_RECALL: f64 = 0.6;

/// Voxels sampled by [`sampled_agreement`].
const LISTS_CHECK_SAMPLE: usize = 1000;

/// The share of [`LISTS_CHECK_SAMPLE`] evenly spaced rows whose answer in `answers` is their
/// brute-force nearest landmark, among the sampled rows that have an answer (the others are
/// searched); 0 when none has.
pub(super) fn sampled_agreement(volume: &Volume, landmarks: &LandmarkSet, answers: &[u32]) -> f64 {
    let n = answers.len();
    let sample: Vec<u32> = (0..n)
        .step_by(n.div_ceil(LISTS_CHECK_SAMPLE).max(1))
        .filter(|&v| answers[v] != NONE)
        .map(|v| v as u32)
        .collect();
    let exact = nearest_of_listed(volume.attributes_slice(), landmarks, &sample, &NoProgress);
    let same = sample
        .iter()
        .zip(&exact)
        .filter(|(&v, &e)| answers[v as usize] == e)
        .count();
    if sample.is_empty() {
        return 0.0;
    }
    same as f64 / sample.len() as f64
}

/// Whether the voxels' lists `knn` are worth using for a level of `landmarks` landmarks over
/// `rows` attribute rows (the lists must be over those rows).
pub fn lists_pay(knn: &KnnGraph, rows: usize, landmarks: usize) -> bool {
    listed_per_row(knn, rows, landmarks) >= LISTED_FROM
}

/// Whether the voxels' lists `knn` two hops deep are worth using for the voxels' answers of
/// a level of `landmarks` landmarks over `rows` rows, where one hop is not ([`lists_pay`]).
pub fn two_hops_pay(knn: &KnnGraph, rows: usize, landmarks: usize) -> bool {
    (TWO_HOPS_FROM..LISTED_FROM).contains(&listed_per_row(knn, rows, landmarks))
}

/// Landmarks a row's list holds on average, k·L/n; 0 for lists over other rows.
pub(super) fn listed_per_row(knn: &KnnGraph, rows: usize, landmarks: usize) -> f64 {
    if knn.n != rows || knn.k == 0 {
        return 0.0;
    }
    knn.k as f64 * landmarks as f64 / rows.max(1) as f64
}

/// The landmark at each attribute row (the lowest index where several share one), or
/// [`NONE`], with a bit per row saying whether it holds one.
pub(super) struct LandmarkRows {
    at: Vec<u32>,
    /// Bit r of word r / 64: row r holds a landmark. The lists' lookups land anywhere in the
    /// rows; the bits (0.7 MB at the thesis size) stay in a core's cache where the 24 MB of
    /// `at` do not, and most rows of a list hold no landmark.
    held: Vec<u64>,
}

impl LandmarkRows {
    /// The landmark at row `r`, or [`NONE`].
    #[inline(always)]
    pub(super) fn get(&self, r: u32) -> u32 {
        let r = r as usize;
        if self.held[r >> 6] >> (r & 63) & 1 == 0 {
            NONE
        } else {
            self.at[r]
        }
    }
}

/// The landmarks' rows among `rows` attribute rows.
pub(super) fn landmark_at_rows(rows: usize, landmarks: &LandmarkSet) -> LandmarkRows {
    let mut at = vec![NONE; rows];
    let mut held = vec![0u64; rows.div_ceil(64)];
    for (l, &v) in landmarks.original_voxel().iter().enumerate() {
        if at[v as usize] == NONE {
            at[v as usize] = l as u32;
            held[v as usize >> 6] |= 1 << (v & 63);
        }
    }
    LandmarkRows { at, held }
}

/// The landmark of `candidates` nearest to padded `q` by (distance, index), or [`NONE`].
fn nearest_of(landmarks: &LandmarkSet, q: &[f32], candidates: impl Iterator<Item = u32>) -> u32 {
    let mut best = (f32::INFINITY, NONE);
    for l in candidates.filter(|&l| l != NONE) {
        let d = sq_dist(q, landmarks.row(l as usize));
        if d < best.0 || (d == best.0 && l < best.1) {
            best = (d, l);
        }
    }
    best.1
}

/// Per attribute row, the nearest of the landmark at that row and the landmarks its list
/// holds; with `two_hops`, where those are none, the nearest of the landmarks its listed
/// rows' lists hold ([`NONE`] where there is still none); how many rows got none; and with
/// `two_hops`, per row whether its answer came two hops deep (empty without).
pub(super) fn listed_voxel_map(
    volume: &Volume,
    landmarks: &LandmarkSet,
    knn: &KnnGraph,
    at: &LandmarkRows,
    two_hops: bool,
    progress: &dyn Progress,
) -> (Vec<u32>, usize, Vec<bool>) {
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let list = |v: usize| &knn.neighbours[v * knn.k..(v + 1) * knn.k];
    // Per chunk of rows: their answers, and each row's listed landmarks (for two hops).
    let chunks: Vec<(Vec<u32>, Vec<u32>, Vec<u32>)> = (0..volume.voxel_count())
        .into_par_iter()
        .step_by(MAP_CHUNK)
        .map_init(
            || (vec![0.0f32; landmarks.stride()], Vec::new(), Vec::new()),
            |(q, found, bounds), start| {
                let end = (start + MAP_CHUNK).min(volume.voxel_count());
                let (mut answers, mut ids, mut ends) = (Vec::new(), Vec::new(), Vec::new());
                for group in (start..end).step_by(LISTED_GROUP) {
                    let group = group..(group + LISTED_GROUP).min(end);
                    found.clear();
                    bounds.clear();
                    for v in group.clone() {
                        found.extend(
                            std::iter::once(at.get(v as u32))
                                .chain(list(v).iter().map(|&u| at.get(u)))
                                .filter(|&l| l != NONE),
                        );
                        bounds.push(found.len());
                    }
                    // The listed landmarks' rows lie anywhere in the level: those of a few
                    // rows are asked for before the first distance, so their loads overlap.
                    for &l in found.iter() {
                        landmarks.prefetch_row(l as usize);
                    }
                    let mut from = 0;
                    for (v, &to) in group.zip(bounds.iter()) {
                        let listed = &found[from..to];
                        from = to;
                        landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                        answers.push(nearest_of(landmarks, q, listed.iter().copied()));
                        if two_hops {
                            ids.extend_from_slice(listed);
                            ends.push(ids.len() as u32);
                        }
                    }
                }
                progress.advance((end - start) as u64);
                (answers, ids, ends)
            },
        )
        .collect();
    let mut out = Vec::with_capacity(volume.voxel_count());
    let (mut ids, mut ends) = (Vec::new(), Vec::new());
    for (answers, chunk_ids, chunk_ends) in chunks {
        out.extend(answers);
        let base = ids.len() as u32;
        ids.extend(chunk_ids);
        ends.extend(chunk_ends.into_iter().map(|e| base + e));
    }
    let mut deep = Vec::new();
    if two_hops {
        deep = out.iter().map(|&a| a == NONE).collect();
        let listed_at = |u: usize| {
            let start = if u == 0 { 0 } else { ends[u - 1] as usize };
            &ids[start..ends[u] as usize]
        };
        out.par_chunks_mut(MAP_CHUNK).enumerate().for_each_init(
            || (vec![0.0f32; landmarks.stride()], Vec::new()),
            |(q, second), (chunk, answers)| {
                for (i, a) in answers.iter_mut().enumerate() {
                    let v = chunk * MAP_CHUNK + i;
                    if *a == NONE {
                        // Listed rows are alike, so their lists repeat landmarks: each is
                        // measured once (the nearest by (distance, index) does not depend on
                        // repeats or order), its row asked for before the first distance.
                        second.clear();
                        second.extend(list(v).iter().flat_map(|&u| listed_at(u as usize)));
                        second.sort_unstable();
                        second.dedup();
                        for &l in second.iter() {
                            landmarks.prefetch_row(l as usize);
                        }
                        landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                        *a = nearest_of(landmarks, q, second.iter().copied());
                    }
                }
            },
        );
    }
    let missing = out.iter().filter(|&&a| a == NONE).count();
    (out, missing, deep)
}

/// One pass over the rows: a row's answer becomes the nearest of its own and its (up to 26)
/// grid neighbours' answers in `previous` (read only, so the pass does not depend on
/// threads); rows answered [`NONE`] stay so only if every neighbour is too. With `moved`
/// (which rows the pass before changed), rows whose block holds no such row keep their
/// answer: their candidates are those the pass before compared, so the result is the same as
/// a pass over every row. Returns the new map and which answers changed. A voxel whose list
/// missed its nearest landmark usually has a grid neighbour whose list did not.
pub(super) fn polish_with_grid_neighbours(
    volume: &Volume,
    landmarks: &LandmarkSet,
    previous: &[u32],
    moved: Option<&[bool]>,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<bool>) {
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let mut out = vec![NONE; previous.len()];
    let mut changed = vec![false; previous.len()];
    out.par_chunks_mut(MAP_CHUNK)
        .zip(changed.par_chunks_mut(MAP_CHUNK))
        .enumerate()
        .for_each_init(
            || (vec![0.0f32; landmarks.stride()], Vec::with_capacity(27)),
            |(q, seen), (chunk, (answers, flags))| {
                for (r, (a, flag)) in answers.iter_mut().zip(flags.iter_mut()).enumerate() {
                    let v = chunk * MAP_CHUNK + r;
                    seen.clear();
                    seen.push(previous[v]);
                    let mut stirred = moved.is_none_or(|m| m[v]);
                    for_each_grid_neighbour(volume, v, |n| {
                        stirred |= moved.is_some_and(|m| m[n]);
                        let l = previous[n];
                        if !seen.contains(&l) {
                            seen.push(l);
                        }
                    });
                    *a = if seen.len() == 1 || !stirred {
                        previous[v]
                    } else {
                        landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                        nearest_of(landmarks, q, seen.iter().copied())
                    };
                    *flag = *a != previous[v];
                }
                progress.advance(answers.len() as u64);
            },
        );
    (out, changed)
}

/// Calls `f` with the attribute row of every voxel of the 3 × 3 × 3 block around row `v`'s
/// voxel (itself included) that lies in the grid and, in a masked volume, inside.
pub(super) fn for_each_grid_neighbour(volume: &Volume, v: usize, mut f: impl FnMut(usize)) {
    let [x, y, z] = volume.dims();
    let rows = volume.row_table();
    let voxel = volume.voxel_of_row(v);
    let (i, j, k) = (voxel % x, (voxel / x) % y, voxel / (x * y));
    for kk in k.saturating_sub(1)..(k + 2).min(z) {
        for jj in j.saturating_sub(1)..(j + 2).min(y) {
            for ii in i.saturating_sub(1)..(i + 2).min(x) {
                let g = ii + x * (jj + y * kk);
                match rows {
                    None => f(g),
                    Some(t) if t[g] != Foreground::OUTSIDE => f(t[g] as usize),
                    Some(_) => {}
                }
            }
        }
    }
}

/// Per landmark, `c` candidate neighbours (nearest first, ties by index, a short list
/// repeating its last): the landmarks its voxel's list holds and those their voxels' lists
/// hold (of its first [`LIST_JOIN_MEMBERS`] listed landmarks), ranked by distance; and the
/// `search_k` of them [`diversify`] keeps (rows of `search_k`, `search_k` ≤ `c`).
pub(super) fn listed_candidates(
    landmarks: &LandmarkSet,
    knn: &KnnGraph,
    at: &LandmarkRows,
    c: usize,
    search_k: usize,
) -> (Vec<u32>, Vec<u32>) {
    let n = landmarks.len();
    let ov = landmarks.original_voxel();
    let list = |v: u32| &knn.neighbours[v as usize * knn.k..(v as usize + 1) * knn.k];
    // Every landmark's own listed landmarks, once: a landmark gathers the lists of its first
    // members, which are those members' own, so each voxel list is read and mapped through
    // `at` once instead of once per landmark that joins it (scattered reads over the voxels'
    // lists and `at`, about nine per landmark).
    let first: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|l| {
            list(ov[l])
                .iter()
                .map(|&u| at.get(u))
                .filter(|&m| m != NONE)
                .collect()
        })
        .collect();
    let mut lists = vec![0u32; n * c];
    let mut diverse = vec![0u32; n * search_k];
    lists
        .par_chunks_mut(c)
        .zip(diverse.par_chunks_mut(search_k))
        .enumerate()
        .for_each(|(l, (row, kept))| {
            let own = &first[l];
            let mut gathered = own.clone();
            for &m in own.iter().take(LIST_JOIN_MEMBERS) {
                gathered.extend_from_slice(&first[m as usize]);
            }
            row.copy_from_slice(&nearest_gathered(
                landmarks,
                l,
                gathered,
                c,
                ((l + 1) % n.max(1)) as u32,
            ));
            // Diversified here while the rows just ranked are still in cache: a second pass
            // over the lists would fetch every candidate's row from memory again.
            kept.copy_from_slice(&diversify(landmarks, l, row, search_k));
        });
    (lists, diverse)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lists(n: usize, k: usize) -> KnnGraph {
        KnnGraph {
            n,
            k,
            neighbours: vec![0; n * k],
            sq_distances: vec![0.0; n * k],
        }
    }

    #[test]
    fn lists_pay_only_over_the_same_rows_with_enough_landmarks() {
        // 90 neighbours, a tenth of the rows landmarks: 9 listed on average.
        assert!(lists_pay(&lists(1000, 90), 1000, 100));
        assert!(!lists_pay(&lists(1000, 90), 1000, 50), "4.5 listed");
        assert!(!lists_pay(&lists(1000, 90), 999, 100), "other rows");
        assert!(!lists_pay(&lists(1000, 0), 1000, 1000), "no neighbours");
        assert!(!lists_pay(&lists(0, 0), 0, 0));
    }
}
