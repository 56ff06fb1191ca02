//! The per-level maps (METHOD.md section 4): nearest landmark of every voxel, the landmark
//! kNN graph, the max-influence landmark of every voxel and the 2D positions derived from it.
//! Brute force while voxels × landmarks is affordable, a verified graph search beyond
//! ([`MapSearch`]).

use super::brute::{
    cell_centre_context, cell_centre_map_with, nearest_landmark_map_with, nearest_of_listed,
    MAP_CHUNK,
};
use super::cell::seeded_search;
use super::graph::{nearest_gathered, LandmarkGraph};
use super::listed;
use super::positions::{check_embedding, voxel_positions, weighted_positions, PositionRule};
use super::{
    interpolate, CellBackend, CellParams, ExactBackend, LandmarkSet, MappingError, SampleGrid,
};
use crate::dr::descent::DescentParams;
use crate::dr::hsne::LandmarkLevel;
use crate::dr::influence::{influence_map, max_influence_landmarks_in, InfluenceMap};
use crate::dr::knn::{self, KnnGraph, KnnParams};
use crate::dr::progress::{NoProgress, Progress};
use crate::volume::Volume;
use rayon::prelude::*;
use std::time::Instant;

/// Neighbours per landmark in the exact landmark kNN graph ([`LevelMaps::graph`]).
pub const DEFAULT_GRAPH_K: usize = 16;
/// Neighbours per landmark in the cell backend's search graph
/// ([`LevelMaps::search_graph`]). Measured on the 64³ × 26 phantom's own level 1 (42,281
/// landmarks, 64² rays, labels TF, `bench --cell-beam`): 32 of 96 reached 0.9632 / 0.9818 /
/// 0.9895 sample agreement with lists of 16 / 24 / 32; 48 of 128 reaches 0.9811 / 0.9906 with
/// 16 / 24, at about the same time per agreement point, and is the first to pass 99 %.
pub const DEFAULT_SEARCH_K: usize = 48;
/// Exact nearest neighbours the search graph's lists are chosen from.
pub const DEFAULT_SEARCH_CANDIDATES: usize = 128;

/// Side of the bricks whose voxels the influence chain takes together
/// ([`Volume::rows_by_brick`]).
const CHAIN_BRICK: usize = 8;

/// Neighbours per landmark of the graph the searched level maps run on (the first of the
/// approximate candidate lists).
pub const MAP_SEARCH_K: usize = 96;

/// The max-influence landmark of every voxel; voxels whose influence row is empty fall back
/// to their nearest landmark `nearest[v]`.
pub fn max_influence_map(
    influence: &InfluenceMap,
    nearest: &[u32],
) -> Result<Vec<u32>, MappingError> {
    fill_max_influence(influence.max_influence(), nearest)
}

/// Most row–landmark pairs that the exact answers of the rows no chain reached may take
/// (seconds on two cores at 26 channels). Past it those rows take the searched nearest
/// landmark, and 2D-position mode needs the full maps for them.
pub const FALLBACK_EXACT_PAIRS: f64 = 2.0e9;

/// The exact nearest landmark of every row whose chain is empty (`best[r]` is `None`), as
/// (row, landmark) in row order, when their count times the landmarks is at most
/// [`FALLBACK_EXACT_PAIRS`]; else `None`.
fn exact_fallbacks(
    volume: &Volume,
    landmarks: &LandmarkSet,
    best: &[Option<u32>],
    progress: &dyn Progress,
) -> Option<Vec<(u32, u32)>> {
    let empty: Vec<u32> = (0..best.len() as u32)
        .filter(|&r| best[r as usize].is_none())
        .collect();
    if empty.len() as f64 * landmarks.len() as f64 > FALLBACK_EXACT_PAIRS {
        return None;
    }
    if empty.is_empty() {
        return Some(Vec::new());
    }
    progress.stage(
        &format!(
            "nearest of {} landmarks for the {} voxels no chain reached",
            landmarks.len(),
            empty.len()
        ),
        empty.len() as u64,
    );
    let found = nearest_of_listed(volume.attributes_slice(), landmarks, &empty, progress);
    let answers = empty.into_iter().zip(found).collect();
    Some(answers)
}

/// `best[v]`, or `nearest[v]` where the voxel's influence row is empty.
fn fill_max_influence(best: Vec<Option<u32>>, nearest: &[u32]) -> Result<Vec<u32>, MappingError> {
    if best.len() != nearest.len() {
        return Err(MappingError::LengthMismatch {
            what: "influence rows vs voxels",
            expected: nearest.len(),
            found: best.len(),
        });
    }
    Ok(best
        .into_iter()
        .zip(nearest)
        .map(|(m, &n)| m.unwrap_or(n))
        .collect())
}

/// Landmarks from which their NN-descent starts from random-projection trees. Landmarks have
/// no grid, so below the voxels' threshold the start would be random candidates only.
const LANDMARK_TREES_FROM: usize = 0;

/// The landmark graphs from an NN-descent over the landmarks' attributes ([`crate::dr::knn`],
/// deterministic), and that graph's measured recall.
fn approximate_graphs(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph_k: usize,
    map_k: usize,
    progress: &dyn Progress,
) -> (LandmarkGraph, LandmarkGraph, LandmarkGraph, f64) {
    let d = volume.channel_count();
    let attrs = volume.attributes_slice();
    let data: Vec<f32> = landmarks
        .original_voxel()
        .iter()
        .flat_map(|&v| attrs[v as usize * d..(v as usize + 1) * d].iter().copied())
        .collect();
    let params = KnnParams {
        k: DEFAULT_SEARCH_CANDIDATES.max(graph_k),
        // The pull rounds, with which the maps' agreement was measured.
        descent: DescentParams {
            tree_from: LANDMARK_TREES_FROM,
            ..DescentParams::pull()
        },
        ..KnnParams::default()
    };
    let (knn, report, _) = knn::build(&data, d, None, &params, progress);
    let (graph, search_graph) = LandmarkGraph::from_candidates(
        landmarks,
        &knn.neighbours,
        knn.k,
        graph_k,
        DEFAULT_SEARCH_K,
    );
    let wide = LandmarkGraph::nearest_of(&knn.neighbours, knn.k, map_k.min(knn.k));
    (graph, search_graph, wide, report.recall)
}

/// Where [`MapSearch::Graph`] takes its landmark candidate lists from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphSource {
    /// An NN-descent over the landmarks' attributes ([`crate::dr::knn`]): needs nothing but
    /// the landmarks, and at the thesis size costs more than the searches.
    Descent,
    /// The level's own transition matrix Tˢ: a landmark's candidates are the landmarks its
    /// row reaches (then those their rows reach, strongest first), ranked by attribute
    /// distance. The hierarchy has already paid for Tˢ, and its rows join landmarks whose
    /// areas of influence overlap, which are near in attribute space.
    Transition,
    /// The voxels' own kNN lists, which the hierarchy was built on ([`listed`]): they give
    /// the voxels' nearest landmarks as well as the graphs, where they hold enough
    /// landmarks ([`listed::lists_pay`]; else as [`Self::Descent`]).
    VoxelLists,
}

/// Candidates gathered per landmark from Tˢ before ranking: enough two-step neighbours to
/// rank [`DEFAULT_SEARCH_CANDIDATES`] from.
const TRANSITION_GATHER: usize = 16 * DEFAULT_SEARCH_CANDIDATES;

/// Landmarks sampled to measure a candidate graph's recall against brute force.
const GRAPH_RECALL_SAMPLE: usize = 200;

/// Per landmark of `level`, `c` candidates (its nearest among the landmarks Tˢ reaches in
/// one step, then two, nearest first, ties by index; a short row repeats its last), and their
/// recall of the exact `c` nearest on a sample.
fn transition_candidates(
    landmarks: &LandmarkSet,
    level: &LandmarkLevel,
    c: usize,
) -> (Vec<u32>, f64) {
    let n = landmarks.len();
    let t = &level.transition;
    let lists: Vec<u32> = (0..n)
        .into_par_iter()
        .flat_map_iter(|l| {
            let (first, weights) = t.row(l);
            let mut order: Vec<usize> = (0..first.len()).collect();
            // Strongest transitions first, so that the two-step gathering follows them.
            order.sort_by(|&a, &b| {
                weights[b]
                    .total_cmp(&weights[a])
                    .then(first[a].cmp(&first[b]))
            });
            let mut gathered: Vec<u32> = first.to_vec();
            for &i in &order {
                if gathered.len() >= TRANSITION_GATHER {
                    break;
                }
                gathered.extend_from_slice(t.row(first[i] as usize).0);
            }
            nearest_gathered(landmarks, l, gathered, c, ((l + 1) % n.max(1)) as u32)
        })
        .collect();
    let lists = (0..JOIN_ROUNDS).fold(lists, |lists, _| {
        neighbours_of_neighbours(landmarks, &lists, c)
    });
    let recall = candidate_recall(landmarks, &lists, c);
    (lists, recall)
}

/// Recall of candidate lists `lists` (rows of `c`) of the exact `c` nearest landmarks, on
/// [`GRAPH_RECALL_SAMPLE`] evenly spaced landmarks.
fn candidate_recall(landmarks: &LandmarkSet, lists: &[u32], c: usize) -> f64 {
    let n = landmarks.len();
    let sample = every_nth_voxel(n, n.div_ceil(GRAPH_RECALL_SAMPLE));
    let exact = landmarks.k_nearest_of_landmarks(&sample, c);
    let found: usize = sample
        .iter()
        .zip(&exact)
        .map(|(&l, exact)| {
            let mine = &lists[l as usize * c..(l as usize + 1) * c];
            exact.iter().filter(|e| mine.contains(e)).count()
        })
        .sum();
    found as f64 / (sample.len() * c).max(1) as f64
}

/// Members of a list whose own lists are joined into it by [`neighbours_of_neighbours`].
const JOIN_MEMBERS: usize = 16;
/// Entries of each joined member's list.
const JOIN_DEPTH: usize = 32;
/// Rounds of [`neighbours_of_neighbours`] after the gathering.
const JOIN_ROUNDS: usize = 1;

/// One local join of candidate lists (rows of `c`, nearest first): each list gains the first
/// [`JOIN_DEPTH`] entries of its first [`JOIN_MEMBERS`] members' lists and keeps its `c`
/// nearest (ties by index). A neighbour's neighbour is often a neighbour; this is one round
/// of NN-descent from a good start.
pub(super) fn neighbours_of_neighbours(
    landmarks: &LandmarkSet,
    lists: &[u32],
    c: usize,
) -> Vec<u32> {
    (0..landmarks.len())
        .into_par_iter()
        .flat_map_iter(|l| {
            let own = &lists[l * c..(l + 1) * c];
            let mut gathered: Vec<u32> = own.to_vec();
            for &m in own.iter().take(JOIN_MEMBERS) {
                let m = m as usize;
                gathered.extend_from_slice(&lists[m * c..m * c + JOIN_DEPTH.min(c)]);
            }
            nearest_gathered(landmarks, l, gathered, c, own[0])
        })
        .collect()
}

/// The landmark graphs from the level's transition matrix ([`GraphSource::Transition`]).
fn transition_graphs(
    landmarks: &LandmarkSet,
    level: &LandmarkLevel,
    graph_k: usize,
    map_k: usize,
) -> (LandmarkGraph, LandmarkGraph, LandmarkGraph, f64) {
    let c = candidates_per_landmark(landmarks, graph_k);
    let (lists, recall) = transition_candidates(landmarks, level, c);
    graphs_of_candidates(landmarks, &lists, c, graph_k, map_k, recall)
}

/// Candidates per landmark that gathered graphs rank: [`DEFAULT_SEARCH_CANDIDATES`] (or
/// `graph_k`), at most every other landmark.
fn candidates_per_landmark(landmarks: &LandmarkSet, graph_k: usize) -> usize {
    DEFAULT_SEARCH_CANDIDATES
        .max(graph_k)
        .min(landmarks.len().saturating_sub(1))
        .max(1)
}

/// The landmark graph, search graph and the searches' `map_k` graph of candidate lists
/// `lists` (rows of `c`), with their measured `recall`.
fn graphs_of_candidates(
    landmarks: &LandmarkSet,
    lists: &[u32],
    c: usize,
    graph_k: usize,
    map_k: usize,
    recall: f64,
) -> (LandmarkGraph, LandmarkGraph, LandmarkGraph, f64) {
    let (graph, search_graph) =
        LandmarkGraph::from_candidates(landmarks, lists, c, graph_k, DEFAULT_SEARCH_K);
    let wide = LandmarkGraph::nearest_of(lists, c, map_k.min(c));
    (graph, search_graph, wide, recall)
}

/// The landmark graphs from the voxels' kNN lists ([`listed::listed_candidates`]).
fn listed_graphs(
    landmarks: &LandmarkSet,
    knn: &KnnGraph,
    at: &listed::LandmarkRows,
    graph_k: usize,
    map_k: usize,
    progress: &dyn Progress,
) -> (LandmarkGraph, LandmarkGraph, LandmarkGraph, f64) {
    let c = candidates_per_landmark(landmarks, graph_k);
    let search_k = DEFAULT_SEARCH_K.min(c);
    progress.stage("landmark graphs from the voxels' kNN lists, diversified", 0);
    let (lists, diverse) = listed::listed_candidates(landmarks, knn, at, c, search_k);
    progress.stage("landmark graphs: their recall on a sample", 0);
    let recall = candidate_recall(landmarks, &lists, c);
    let graph = LandmarkGraph::nearest_of(&lists, c, graph_k);
    let wide = LandmarkGraph::nearest_of(&lists, c, map_k.min(c));
    let search_graph = LandmarkGraph::from_rows(search_k, diverse);
    (graph, search_graph, wide, recall)
}

/// Nearest landmark of every voxel by graph search. Each x-row of the grid is one sequential
/// task (so the result does not depend on threads); a voxel's seeds are the landmark at that
/// voxel, its max-influence landmark and the answer for the voxel before it in the row.
fn searched_voxel_map(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    max_influence: Option<&[Option<u32>]>,
    beam: usize,
    progress: &dyn Progress,
) -> Vec<u32> {
    let n = volume.voxel_count();
    let mut own = vec![u32::MAX; n];
    for (l, &v) in landmarks.original_voxel().iter().enumerate() {
        if own[v as usize] == u32::MAX {
            own[v as usize] = l as u32;
        }
    }
    let d = volume.channel_count();
    let attrs = volume.attributes_slice();
    let x = volume.dims()[0].max(1);
    let mut out = vec![0u32; n];
    out.par_chunks_mut(x).enumerate().for_each_init(
        || vec![0.0f32; landmarks.stride()],
        |q, (row, answers)| {
            let mut previous = None;
            for (i, a) in answers.iter_mut().enumerate() {
                let v = row * x + i;
                landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                let influence = max_influence.and_then(|m| m[v]);
                let seeds = [
                    Some(own[v]),
                    influence,
                    previous,
                    Some((v % landmarks.len()) as u32),
                ];
                let id = seeded_search(landmarks, graph, q, seeds.into_iter().flatten(), beam)
                    .unwrap_or(0);
                *a = id;
                previous = Some(id);
            }
            progress.advance(answers.len() as u64);
        },
    );
    out
}

/// Most passes of [`refine_voxel_map`] after the first search.
const MAP_REFINE_PASSES: usize = 3;

/// One more search per voxel seeded by its own answer and those of its 26 grid neighbours in
/// `previous` (read only, so the pass does not depend on threads), and how many answers
/// changed. A voxel's true nearest landmark often sits across a class boundary that no graph
/// edge crosses; a neighbour on the other side has found it.
fn refine_voxel_map(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    previous: &[u32],
    beam: usize,
    progress: &dyn Progress,
) -> (Vec<u32>, usize) {
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let mut out = vec![0u32; previous.len()];
    let changed = out
        .par_chunks_mut(MAP_CHUNK)
        .enumerate()
        .map_init(
            || (vec![0.0f32; landmarks.stride()], Vec::with_capacity(27)),
            |(q, seeds), (chunk, answers)| {
                let mut changed = 0;
                for (r, a) in answers.iter_mut().enumerate() {
                    let v = chunk * MAP_CHUNK + r;
                    landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                    seeds.clear();
                    seeds.push(previous[v]);
                    listed::for_each_grid_neighbour(volume, v, |n| seeds.push(previous[n]));
                    let id = seeded_search(landmarks, graph, q, seeds.iter().copied(), beam)
                        .unwrap_or(previous[v]);
                    changed += (id != previous[v]) as usize;
                    *a = id;
                }
                progress.advance(answers.len() as u64);
                changed
            },
        )
        .sum();
    (out, changed)
}

/// Nearest landmark of every cell centre (as [`cell_centre_map`]) by graph search seeded by
/// the eight corners' nearest landmarks and the previous cell's answer in the row.
fn searched_cell_centre_map(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    voxel_nearest: &[u32],
    beam: usize,
    progress: &dyn Progress,
) -> Vec<u32> {
    let grid = SampleGrid::of(volume);
    let x = volume.dims()[0];
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let mut out = vec![0u32; volume.grid_voxel_count()];
    out.par_chunks_mut(x.max(1)).enumerate().for_each_init(
        || vec![0.0f32; landmarks.stride()],
        |q, (row, answers)| {
            let mut previous = None;
            for (i, a) in answers.iter_mut().enumerate() {
                let v = row * x + i;
                let Some(ctx) = cell_centre_context(&grid, v) else {
                    continue;
                };
                let corners = ctx.corners.map(|c| voxel_nearest[c as usize]);
                // Voronoi cells are convex: when every corner's nearest landmark is one and
                // the same, so is the centre's (a convex combination of the corners).
                if corners.iter().all(|&c| c == corners[0]) {
                    *a = corners[0];
                    previous = Some(corners[0]);
                    continue;
                }
                interpolate(attrs, d, &ctx, q);
                let seeds = corners.into_iter().chain(previous);
                let id = seeded_search(landmarks, graph, q, seeds, beam).unwrap_or(0);
                *a = id;
                previous = Some(id);
            }
            progress.advance(answers.len() as u64);
        },
    );
    out
}

/// What the hierarchy already knows that a searched build may start from.
#[derive(Debug, Clone, Copy, Default)]
struct Known<'a> {
    /// The level itself, to gather the landmark graphs from its transition matrix.
    transition: Option<&'a LandmarkLevel>,
    /// The voxels' kNN lists the hierarchy was built on ([`listed`]).
    lists: Option<&'a KnnGraph>,
}

/// The maps a searched build gives.
struct SearchedMaps {
    nearest: Vec<u32>,
    cell_nearest: Vec<u32>,
    graph: LandmarkGraph,
    search_graph: LandmarkGraph,
    verification: MapVerification,
}

/// The voxels' answers from their kNN lists `knn` (two hops deep with `deep`) and how many
/// rows got none, kept only where they agree with brute force on a sample as well as the
/// search would: on smooth low-dimensional data a voxel's list spans so small a neighbourhood
/// that it misses nearer landmarks (MNI152, 3 channels: 0.9891 of voxels). Answers two hops
/// deep are not checked here but after the graph descent that follows them
/// ([`finish_listed_answers`]): at the thesis size's level 3 (0.46 landmarks per list) they
/// fell below the bar alone.
fn checked_listed_answers(
    volume: &Volume,
    landmarks: &LandmarkSet,
    knn: &KnnGraph,
    at: &listed::LandmarkRows,
    deep: bool,
    progress: &dyn Progress,
) -> Option<ListedAnswers> {
    progress.stage(
        if deep {
            "nearest landmark per voxel from the kNN lists, two hops deep"
        } else {
            "nearest landmark per voxel from the kNN lists"
        },
        volume.voxel_count() as u64,
    );
    let answers = listed::listed_voxel_map(volume, landmarks, knn, at, deep, progress);
    if deep {
        return Some(answers);
    }
    progress.stage("checking the lists' answers against brute force", 0);
    lists_agree(volume, landmarks, &answers.0, progress).then_some(answers)
}

/// The voxels' answers from their lists, how many rows got none, and per row whether its
/// answer came two hops deep (empty when none did).
type ListedAnswers = (Vec<u32>, usize, Vec<bool>);

/// Whether `answers` agree with brute force on a sample of voxels as well as the search
/// would ([`listed::LISTS_MIN_AGREEMENT`]); a note says so when they do not.
fn lists_agree(
    volume: &Volume,
    landmarks: &LandmarkSet,
    answers: &[u32],
    progress: &dyn Progress,
) -> bool {
    let agreement = listed::sampled_agreement(volume, landmarks, answers);
    if agreement >= listed::LISTS_MIN_AGREEMENT {
        return true;
    }
    progress.note(&format!(
        "the voxels' kNN lists agree with brute force on {agreement:.4} of sampled voxels \
         (below {}): searching instead",
        listed::LISTS_MIN_AGREEMENT
    ));
    false
}

/// The voxels' answers from their lists `(answers, missing)` made whole: led on by a graph
/// descent with the list `deep` where they came two hops deep, searched where the lists held no landmark,
/// and polished by the grid neighbours' answers. Answers two hops deep are then checked
/// against brute force on a sample ([`lists_agree`]); `None` when they fail.
#[allow(clippy::too_many_arguments)]
fn finish_listed_answers(
    volume: &Volume,
    landmarks: &LandmarkSet,
    wide: &LandmarkGraph,
    best_influence: Option<&[Option<u32>]>,
    (mut nearest, missing, two_hops): ListedAnswers,
    deep: Option<usize>,
    sp: MapSearchParams,
    progress: &dyn Progress,
) -> Option<Vec<u32>> {
    let n = volume.voxel_count() as u64;
    if let Some(beam) = deep {
        progress.stage("graph descent from the answers two hops deep", n);
        descend_from_answers(
            volume,
            landmarks,
            wide,
            &mut nearest,
            &two_hops,
            beam,
            progress,
        );
    }
    if missing > 0 {
        progress.stage(
            &format!("graph search: {missing} voxels whose lists hold no landmark"),
            missing as u64,
        );
        search_unlisted(
            volume,
            landmarks,
            wide,
            best_influence,
            &mut nearest,
            sp.first_beam,
            progress,
        );
    }
    let mut moved: Option<Vec<bool>> = None;
    for pass in 1..=sp.refine_passes {
        progress.stage(&format!("grid neighbours' answers, pass {pass}"), n);
        let (next, changed) = listed::polish_with_grid_neighbours(
            volume,
            landmarks,
            &nearest,
            moved.as_deref(),
            progress,
        );
        nearest = next;
        if !changed.contains(&true) {
            break;
        }
        moved = Some(changed);
    }
    if deep.is_some() {
        progress.stage("checking the answers two hops deep against brute force", 0);
        if !lists_agree(volume, landmarks, &nearest, progress) {
            return None;
        }
    }
    Some(nearest)
}

/// The nearest-landmark maps and landmark graphs of [`MapSearch::Graph`]: from the voxels'
/// kNN lists where they pay ([`listed::lists_pay`]), else from a landmark graph (an
/// NN-descent, or the level's transition matrix) and seeded searches, the voxels' answers
/// still from the lists two hops deep where those pay ([`listed::two_hops_pay`]); then the
/// cell centres by search, and a check against brute force on a sample.
fn searched_maps(
    volume: &Volume,
    landmarks: &LandmarkSet,
    best_influence: Option<&[Option<u32>]>,
    graph_k: usize,
    (sp, known): (MapSearchParams, Known<'_>),
    seconds: &mut MapSeconds,
    progress: &dyn Progress,
) -> SearchedMaps {
    let clock = Instant::now();
    let rows = volume.voxel_count();
    let n = rows as u64;
    let lists = known
        .lists
        .filter(|k| listed::lists_pay(k, rows, landmarks.len()));
    let two_hops = known
        .lists
        .filter(|k| listed::two_hops_pay(k, rows, landmarks.len()));
    let answering = lists.or(two_hops);
    // A level without a transition row per landmark (none is stored for some) has nothing
    // to gather from.
    let transition = known
        .transition
        .filter(|l| l.transition.nrows() == landmarks.len() && l.transition.nnz() > 0);
    let at = answering.map(|_| listed::landmark_at_rows(rows, landmarks));
    let listed_answers = match (answering, &at) {
        (Some(knn), Some(at)) => {
            checked_listed_answers(volume, landmarks, knn, at, lists.is_none(), progress)
        }
        _ => None,
    };
    let lists = lists.filter(|_| listed_answers.is_some());
    seconds.nearest = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let (graph, search_graph, wide, recall) = match (lists, &at, transition) {
        (Some(knn), Some(at), _) => {
            let graphs = listed_graphs(landmarks, knn, at, graph_k, sp.graph_k, progress);
            if graphs.3 >= listed::LISTS_MIN_RECALL {
                graphs
            } else {
                progress.note(&format!(
                    "the landmark graph from the voxels' kNN lists recalls {:.3} of the \
                     nearest landmarks (below {}): NN-descent instead",
                    graphs.3,
                    listed::LISTS_MIN_RECALL
                ));
                approximate_graphs(volume, landmarks, graph_k, sp.graph_k, progress)
            }
        }
        (_, _, Some(level)) => {
            progress.stage("landmark graphs from the level's transition matrix", 0);
            transition_graphs(landmarks, level, graph_k, sp.graph_k)
        }
        // The graph's own descent reports its stages ("kNN graph: …").
        _ => approximate_graphs(volume, landmarks, graph_k, sp.graph_k, progress),
    };
    seconds.graph = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let deep = two_hops
        .filter(|_| lists.is_none())
        .map(|knn| deep_beam(knn, rows, landmarks.len()));
    let finished = listed_answers.and_then(|answers| {
        let (wide, best) = (&wide, best_influence);
        finish_listed_answers(volume, landmarks, wide, best, answers, deep, sp, progress)
    });
    let mut nearest = match finished {
        Some(nearest) => nearest,
        None => {
            progress.stage("graph search: nearest landmark per voxel", n);
            let mut nearest = searched_voxel_map(
                volume,
                landmarks,
                &wide,
                best_influence,
                sp.first_beam,
                progress,
            );
            for pass in 1..=sp.refine_passes {
                progress.stage(&format!("graph search: refining, pass {pass}"), n);
                let (next, changed) =
                    refine_voxel_map(volume, landmarks, &wide, &nearest, sp.refine_beam, progress);
                nearest = next;
                if changed == 0 {
                    break;
                }
            }
            nearest
        }
    };
    // Only a row no list, neighbour or search reached (none in practice) is still unanswered.
    nearest
        .iter_mut()
        .filter(|a| **a == listed::NONE)
        .for_each(|a| *a = 0);
    // The corners' lists do not serve the cell centres: on the 64³ phantom's level 1 the
    // nearest of the corners' answers and listed landmarks was the centre's nearest for only
    // 20 % of centres (averaging eight noisy voxels lands far from each of them).
    let cell_nearest = if sp.cell_beam == 0 {
        Vec::new()
    } else {
        progress.stage("graph search: nearest landmark per cell", n);
        searched_cell_centre_map(volume, landmarks, &wide, &nearest, sp.cell_beam, progress)
    };
    progress.stage("checking the maps against brute force", 0);
    let verification = verify(volume, landmarks, &nearest, &cell_nearest, recall);
    seconds.nearest += clock.elapsed().as_secs_f64();
    SearchedMaps {
        nearest,
        cell_nearest,
        graph,
        search_graph,
        verification,
    }
}

/// A graph search for each row of `nearest` still [`listed::NONE`], seeded by its
/// max-influence landmark and its row neighbours' answers.
fn search_unlisted(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    best_influence: Option<&[Option<u32>]>,
    nearest: &mut [u32],
    beam: usize,
    progress: &dyn Progress,
) {
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let unlisted: Vec<usize> = (0..nearest.len())
        .filter(|&v| nearest[v] == listed::NONE)
        .collect();
    let found: Vec<u32> = {
        let nearest = &*nearest;
        unlisted
            .par_iter()
            .map_init(
                || vec![0.0f32; landmarks.stride()],
                |q, &v| {
                    landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                    let seeds = [
                        best_influence.and_then(|m| m[v]),
                        v.checked_sub(1).map(|u| nearest[u]),
                        nearest.get(v + 1).copied(),
                        Some((v % landmarks.len()) as u32),
                    ];
                    progress.advance(1);
                    seeded_search(landmarks, graph, q, seeds.into_iter().flatten(), beam)
                        .unwrap_or(0)
                },
            )
            .collect()
    };
    for (v, id) in unlisted.into_iter().zip(found) {
        nearest[v] = id;
    }
}

/// The list of the descent from the answers two hops deep ([`descend_from_answers`]), on the
/// [`MAP_SEARCH_K`]-neighbour graph. Measured against brute force over every voxel of MNI152
/// (half resolution, masked; `examples/real_maps_probe`), levels 2 / 3: the two-hop answers
/// alone 0.9984 / 0.9963; a descent of list 1 / 2 / 4 on the 16-neighbour graph 0.9993 /
/// 0.9994 / 0.9996 at level 2, 0.9994 / 0.9995 / 0.9995 at level 3; list 2 on this graph
/// 1.0000 / 0.9996 (the NN-descent search: 0.9991 / 1.0000). On the 128³ phantom's level 2
/// (2,000 sampled voxels) 0.9985 without, 0.9985 on 16 neighbours (1.8 s), 0.999 on this
/// graph (7.5 s), against 78.5 s for the seeded searches that gave 0.9975.
const DEEP_BEAM: usize = 2;

/// The descent's list where the voxels' lists hold fewer than [`SPARSE_LISTS_BELOW`]
/// landmarks each: the answers two hops deep are then further off. At the thesis size's level
/// 3 (30,624 landmarks, 0.46 per list; 2,000 sampled voxels) a list of 2 / 4 / 8 agreed on
/// 0.9965 / 0.9975 / 0.9985 of voxels in 10.8 / 17.3 / 30.0 s, against 0.998 for the seeded
/// searches (102.5 s).
const SPARSE_DEEP_BEAM: usize = 8;

/// Landmarks per voxel list below which the descent takes [`SPARSE_DEEP_BEAM`].
const SPARSE_LISTS_BELOW: f64 = 1.0;

/// The list of the descent from answers two hops deep on lists `knn` over `rows` rows, for
/// `landmarks` landmarks.
fn deep_beam(knn: &KnnGraph, rows: usize, landmarks: usize) -> usize {
    if listed::listed_per_row(knn, rows, landmarks) < SPARSE_LISTS_BELOW {
        SPARSE_DEEP_BEAM
    } else {
        DEEP_BEAM
    }
}

/// Every answered row takes the best of a best-first search on `graph` seeded by its
/// answer: an answer from the lists two hops deep is near the nearest landmark but not always
/// it, and the graph leads on from there. The search keeps a list of `beam` for rows answered
/// two hops deep (`two_hops[r]`; every row when `two_hops` is empty), and at most
/// [`DEEP_BEAM`] for rows whose own list held a landmark, which is their nearest landmark
/// wherever the list is exact. Keeping those answers without a search lost too much: at the
/// thesis size's level 3 0.9975 of sampled voxels against 0.9985, at level 2 0.9975 against
/// 0.999.
fn descend_from_answers(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    nearest: &mut [u32],
    two_hops: &[bool],
    beam: usize,
    progress: &dyn Progress,
) {
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    nearest.par_chunks_mut(MAP_CHUNK).enumerate().for_each_init(
        || vec![0.0f32; landmarks.stride()],
        |q, (chunk, answers)| {
            for (i, a) in answers.iter_mut().enumerate() {
                let v = chunk * MAP_CHUNK + i;
                if *a != listed::NONE {
                    let deep = two_hops.get(v).copied().unwrap_or(true);
                    let list = if deep { beam } else { beam.min(DEEP_BEAM) };
                    landmarks.pad_into(&attrs[v * d..(v + 1) * d], q);
                    *a = seeded_search(landmarks, graph, q, [*a], list).unwrap_or(*a);
                }
            }
            progress.advance(answers.len() as u64);
        },
    );
}

/// Brute force on [`MAP_VERIFY_SAMPLE`] evenly spaced voxels and cell centres.
fn verify(
    volume: &Volume,
    landmarks: &LandmarkSet,
    nearest: &[u32],
    cell_nearest: &[u32],
    graph_recall: f64,
) -> MapVerification {
    let n = volume.voxel_count();
    let sample = every_nth_voxel(n, n.div_ceil(MAP_VERIFY_SAMPLE));
    let grid = SampleGrid::of(volume);
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    // The cells checked are those whose lowest corner is a sampled (foreground) voxel.
    let cells: Vec<u32> = sample
        .iter()
        .map(|&r| volume.voxel_of_row(r as usize) as u32)
        .collect();
    let exact_voxels = nearest_of_listed(attrs, landmarks, &sample, &NoProgress);
    let exact_cells: Vec<u32> = if cell_nearest.is_empty() {
        Vec::new()
    } else {
        let stride = landmarks.stride();
        let mut queries = vec![0.0f32; cells.len() * stride];
        for (&cell, q) in cells.iter().zip(queries.chunks_exact_mut(stride)) {
            let ctx = cell_centre_context(&grid, cell as usize)
                .expect("a cell with an inside corner has a centre");
            interpolate(attrs, d, &ctx, q);
        }
        landmarks.nearest_of_many(&queries)
    };
    let share = |at: &[u32], exact: &[u32], found: &[u32]| {
        let same = at
            .iter()
            .zip(exact)
            .filter(|(&v, &e)| found[v as usize] == e)
            .count();
        same as f64 / at.len().max(1) as f64
    };
    MapVerification {
        sampled: sample.len(),
        voxel_agreement: share(&sample, &exact_voxels, nearest),
        cell_agreement: (!cell_nearest.is_empty())
            .then(|| share(&cells, &exact_cells, cell_nearest)),
        graph_recall,
    }
}

/// `ceil(voxels / step)` voxel indices 0, step, 2·step, …: a synthetic landmark set for timing
/// NN queries without building a hierarchy. Not an HSNE level: its landmarks are spread
/// evenly over the grid, not over the data's structure.
pub fn every_nth_voxel(voxels: usize, step: usize) -> Vec<u32> {
    (0..voxels).step_by(step.max(1)).map(|v| v as u32).collect()
}

/// How [`LevelMaps`] finds nearest landmarks and builds its landmark graphs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapSearch {
    /// Brute force: exact, but voxels × landmarks distances twice (per voxel and per cell
    /// centre) plus landmarks² for the graphs.
    Exact,
    /// A landmark graph (an NN-descent over the landmarks, or for side-by-side measurement
    /// the level's transition matrix: [`GraphSource`]), then a best-first search per
    /// voxel and per cell centre seeded by its own landmark, its max-influence landmark and
    /// its row neighbour's answer; checked against brute force on a sample
    /// ([`MapVerification`]).
    Graph,
}

/// Up to this many voxel × landmark pairs [`MapSearch::auto`] picks brute force: about 70 s
/// on 2 cores at the measured 3.35 ns per 26-D distance (both maps).
pub const EXACT_MAP_PAIRS: f64 = 2.0e10;

/// Below this many landmarks [`MapSearch::auto`] keeps brute force whatever the volume: a
/// searched voxel costs about as much as 2 × 15,000 landmark distances (measured with the
/// `maps_probe` example on the 64³ phantom: 12.8 s of searches for 262,144 voxels on 2 cores,
/// with the earlier 96-candidate landmark graph).
pub const GRAPH_FROM_LANDMARKS: usize = 15_000;

/// Entries of the search list of a voxel's first search.
pub const MAP_SEARCH_BEAM: usize = 16;

/// Search list of a cell centre's search in graph-searched maps; 0 builds no cell centres.
/// A centre is one more seed of the `cell` backend's search. At the thesis size the centres
/// took 71.1 / 116.4 / 397.0 s of a level's first maps (levels 3 / 2 / 1), most of it, and
/// gained little. On 20,000 random samples at lists of 8 / 16 / 24 the backend agreed with
/// brute force on 0.9523 / 0.9848 / 0.9937 with them and 0.9458 / 0.9830 / 0.9929 without
/// at level 3; at level 2 0.9016 / 0.9615 / 0.9820 and 0.8933 / 0.9586 / 0.9807
/// (`examples/cell_seed_probe`, benches/results/2026-12-24-first-full-maps). A slightly
/// longer list buys as much for nothing. Brute-force maps still give the exact centres.
pub const MAP_CELL_CENTRE_BEAM: usize = 0;

/// Entries of the search list in the refinement passes, which start from good seeds: on the
/// 64³ phantom (`maps_probe`, 37,450 landmarks) a list of 4 gave the same answers on the
/// 2,000-point check as 16, in 12.8 s of searches instead of 20.0 s (96-candidate graph).
pub const MAP_REFINE_BEAM: usize = 4;

/// How [`MapSearch::Graph`] searches: the graph it runs on and its search lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapSearchParams {
    /// Neighbours per landmark of the graph the searches run on (at most
    /// [`DEFAULT_SEARCH_CANDIDATES`]).
    pub graph_k: usize,
    /// Search list of a voxel's first search and of a cell centre's search.
    pub first_beam: usize,
    /// Search list of the refinement passes.
    pub refine_beam: usize,
    /// Most refinement passes.
    pub refine_passes: usize,
    /// Search list of a cell centre's search, seeded by its corners' answers; 0 builds no
    /// cell centres ([`MAP_CELL_CENTRE_BEAM`]).
    pub cell_beam: usize,
}

impl Default for MapSearchParams {
    fn default() -> Self {
        Self {
            graph_k: MAP_SEARCH_K,
            first_beam: MAP_SEARCH_BEAM,
            refine_beam: MAP_REFINE_BEAM,
            refine_passes: MAP_REFINE_PASSES,
            cell_beam: MAP_CELL_CENTRE_BEAM,
        }
    }
}

/// Voxels (and as many cell centres) checked against brute force after a graph search.
pub const MAP_VERIFY_SAMPLE: usize = 2000;

impl MapSearch {
    /// Brute force while `voxels × landmarks` ≤ [`EXACT_MAP_PAIRS`] or there are fewer than
    /// [`GRAPH_FROM_LANDMARKS`] landmarks (then it is also the cheaper), the graph beyond.
    pub fn auto(voxels: usize, landmarks: usize) -> Self {
        if voxels as f64 * landmarks as f64 <= EXACT_MAP_PAIRS || landmarks < GRAPH_FROM_LANDMARKS {
            Self::Exact
        } else {
            Self::Graph
        }
    }
}

/// How far graph-searched maps are from brute force, measured on evenly spaced samples.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapVerification {
    /// Voxels checked (and as many cell centres).
    pub sampled: usize,
    /// Share of the sampled voxels whose nearest landmark equals brute force's.
    pub voxel_agreement: f64,
    /// The same for the cell centres; `None` for maps without them.
    pub cell_agreement: Option<f64>,
    /// Recall of the approximate landmark kNN graph the searches ran on.
    pub graph_recall: f64,
}

/// The hierarchy `levels` is of `volume` and has a level `level`.
fn check_level(
    volume: &Volume,
    levels: &[LandmarkLevel],
    level: usize,
) -> Result<(), MappingError> {
    if level == 0 || level > levels.len() {
        return Err(MappingError::NoSuchLevel {
            level,
            levels: levels.len(),
        });
    }
    if levels[0].influence.nrows() != volume.voxel_count() {
        return Err(MappingError::LengthMismatch {
            what: "hierarchy voxels vs volume voxels",
            expected: volume.voxel_count(),
            found: levels[0].influence.nrows(),
        });
    }
    Ok(())
}

/// Every voxel's max-influence landmark on each of levels 1 to `level` (element `s − 1` for
/// level s; `None` where the chain is empty), from one chain per voxel taken brick by brick
/// ([`max_influence_landmarks_in`]), reported to `progress` as one stage.
pub fn chain_levels(
    volume: &Volume,
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    progress: &dyn Progress,
) -> Vec<Vec<Option<u32>>> {
    progress.stage(
        &format!("level {level} maps: chaining the influence"),
        volume.voxel_count() as u64,
    );
    let order = volume.rows_by_brick(CHAIN_BRICK);
    max_influence_landmarks_in(levels, level, threshold, &order, progress)
}

/// Seconds spent building each map.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapSeconds {
    /// Landmark rows, the per-voxel and the per-cell nearest landmark.
    pub nearest: f64,
    /// The landmark kNN graph and the search graph.
    pub graph: f64,
    /// The influence chain and the max-influence landmark.
    pub influence: f64,
}

/// Everything the renderers need from one level besides its embedding and TF.
#[derive(Debug, Clone)]
pub struct LevelMaps {
    /// The level's landmark rows.
    pub landmarks: LandmarkSet,
    /// Nearest landmark (attribute space) of every voxel: exact, or searched ([`Self::search`]).
    pub nearest: Vec<u32>,
    /// Nearest landmark of every trilinear cell's centre ([`cell_centre_map`]), likewise;
    /// empty where the maps have none ([`Self::has_cell_centres`]).
    pub cell_nearest: Vec<u32>,
    /// Landmark kNN graph (`graph_k` neighbours; exact, or from the approximate graph).
    pub graph: LandmarkGraph,
    /// The cell backend's search graph: [`LandmarkGraph::diversified`] with
    /// [`DEFAULT_SEARCH_K`] neighbours from [`DEFAULT_SEARCH_CANDIDATES`].
    pub search_graph: LandmarkGraph,
    /// Max-influence landmark of every voxel (nearest landmark where the chain is empty, and
    /// everywhere when the maps were built without influence).
    pub max_influence: Vec<u32>,
    /// Voxels whose max-influence landmark fell back to the nearest one.
    pub fallback_voxels: usize,
    /// The influence map the maps were built from, kept for the weighted-average positions.
    pub influence: Option<InfluenceMap>,
    /// Build time of each part.
    pub seconds: MapSeconds,
    /// How the nearest landmarks and graphs were found.
    pub search: MapSearch,
    /// For [`MapSearch::Graph`]: agreement with brute force on a sample.
    pub verification: Option<MapVerification>,
    /// Which maps were built: all of them, or only what 2D-position mode needs.
    pub scope: MapScope,
}

/// Which of a level's maps a [`LevelMaps`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MapScope {
    /// Every map.
    Full,
    /// The landmark rows and every voxel's max-influence landmark only: what 2D-position
    /// mode, the exact backend and HNSW need. The per-voxel and per-cell nearest landmarks
    /// and the graphs are empty ([`LevelMaps::positions_only`]).
    Positions,
}

impl LevelMaps {
    /// The maps of level `level` (1-based, as in [`influence_map`]) of `levels`, with
    /// influence threshold `threshold` and `graph_k` graph neighbours.
    pub fn for_level(
        volume: &Volume,
        levels: &[LandmarkLevel],
        level: usize,
        threshold: f32,
        graph_k: usize,
    ) -> Result<Self, MappingError> {
        Self::for_level_with(
            volume,
            levels,
            None,
            level,
            threshold,
            graph_k,
            true,
            &NoProgress,
        )
    }

    /// [`Self::for_level`], keeping the chained influence map only when `keep_influence` (it
    /// is needed for [`PositionRule::WeightedAverage`] alone). Without it only the
    /// max-influence landmark per voxel is kept: the chained rows of a coarse level grow with
    /// every scale, and at the thesis size level 2's do not fit in 24 GiB beside the
    /// hierarchy (measured: killed for memory). Each step is a `progress` stage (at the
    /// thesis size the maps of level 1 took a quarter of an hour by graph search alone).
    /// Where the voxels' kNN lists `lists` (the hierarchy's own graph) are given and hold
    /// enough of the level's landmarks, the maps start from them ([`GraphSource::VoxelLists`]).
    #[allow(clippy::too_many_arguments)]
    pub fn for_level_with(
        volume: &Volume,
        levels: &[LandmarkLevel],
        lists: Option<&KnnGraph>,
        level: usize,
        threshold: f32,
        graph_k: usize,
        keep_influence: bool,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        check_level(volume, levels, level)?;
        let clock = Instant::now();
        let (best, influence) = if keep_influence {
            progress.stage(&format!("level {level} maps: chaining the influence"), 0);
            let influence = influence_map(levels, level, threshold);
            (influence.max_influence(), Some(influence))
        } else {
            let mut chained = chain_levels(volume, levels, level, threshold, progress);
            (chained.pop().expect("one per level"), None)
        };
        let seconds = clock.elapsed().as_secs_f64();
        Self::from_chain(
            volume,
            levels,
            lists,
            level,
            (best, seconds),
            influence,
            graph_k,
            progress,
        )
    }

    /// The maps of level `level` from its voxels' max-influence landmarks `best` (as
    /// [`chain_levels`] gives them, chained in `seconds`), searched as
    /// [`Self::for_level_with`] does.
    #[allow(clippy::too_many_arguments)]
    pub fn from_chain(
        volume: &Volume,
        levels: &[LandmarkLevel],
        lists: Option<&KnnGraph>,
        level: usize,
        (best, seconds): (Vec<Option<u32>>, f64),
        influence: Option<InfluenceMap>,
        graph_k: usize,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        check_level(volume, levels, level)?;
        let original_voxel = &levels[level - 1].original_voxel;
        let search = MapSearch::auto(volume.voxel_count(), original_voxel.len());
        let mut maps = Self::build_from(
            volume,
            original_voxel,
            Some(best),
            influence,
            graph_k,
            (
                search,
                MapSearchParams::default(),
                Known {
                    transition: None,
                    lists,
                },
            ),
            progress,
        )?;
        maps.seconds.influence += seconds;
        Ok(maps)
    }

    /// The maps of the landmarks whose voxels are `original_voxel`; without `influence` the
    /// max-influence map is the nearest-landmark map. Brute force or graph search by
    /// [`MapSearch::auto`].
    pub fn build(
        volume: &Volume,
        original_voxel: &[u32],
        influence: Option<InfluenceMap>,
        graph_k: usize,
    ) -> Result<Self, MappingError> {
        let search = MapSearch::auto(volume.voxel_count(), original_voxel.len());
        Self::build_with(
            volume,
            original_voxel,
            influence,
            graph_k,
            search,
            &NoProgress,
        )
    }

    /// [`Self::build`] with the search chosen by the caller, each step a `progress` stage.
    pub fn build_with(
        volume: &Volume,
        original_voxel: &[u32],
        influence: Option<InfluenceMap>,
        graph_k: usize,
        search: MapSearch,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        let best = influence.as_ref().map(InfluenceMap::max_influence);
        Self::build_from(
            volume,
            original_voxel,
            best,
            influence,
            graph_k,
            (search, MapSearchParams::default(), Known::default()),
            progress,
        )
    }

    /// [`Self::build_with`] by graph search with `params` (for measuring them side by side).
    pub fn build_searched(
        volume: &Volume,
        original_voxel: &[u32],
        graph_k: usize,
        params: MapSearchParams,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        Self::build_from(
            volume,
            original_voxel,
            None,
            None,
            graph_k,
            (MapSearch::Graph, params, Known::default()),
            progress,
        )
    }

    /// Graph-searched maps of level `level` of `levels` with `params`, the seeds `best` and
    /// the landmark graphs from `source` (for measuring the designs side by side).
    #[allow(clippy::too_many_arguments)]
    pub fn build_searched_from(
        volume: &Volume,
        levels: &[LandmarkLevel],
        knn: Option<&KnnGraph>,
        level: usize,
        best: Option<Vec<Option<u32>>>,
        graph_k: usize,
        params: MapSearchParams,
        source: GraphSource,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        let Some(lv) = level.checked_sub(1).and_then(|i| levels.get(i)) else {
            return Err(MappingError::NoSuchLevel {
                level,
                levels: levels.len(),
            });
        };
        let known = Known {
            transition: (source == GraphSource::Transition).then_some(lv),
            lists: (source == GraphSource::VoxelLists).then_some(knn).flatten(),
        };
        Self::build_from(
            volume,
            &lv.original_voxel,
            best,
            None,
            graph_k,
            (MapSearch::Graph, params, known),
            progress,
        )
    }

    /// [`Self::build_with`] from the per-voxel strongest landmarks `best_influence`
    /// ([`InfluenceMap::max_influence`]), with the influence map kept only when given, each
    /// step a `progress` stage.
    fn build_from(
        volume: &Volume,
        original_voxel: &[u32],
        best_influence: Option<Vec<Option<u32>>>,
        influence: Option<InfluenceMap>,
        graph_k: usize,
        (search, sp, known): (MapSearch, MapSearchParams, Known<'_>),
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        let mut seconds = MapSeconds::default();
        let clock = Instant::now();
        let landmarks = LandmarkSet::from_volume(volume, original_voxel)?;
        // best_influence seeds the graph search and gives the max-influence map alike.
        // One landmark has no graph to search.
        let search = if landmarks.len() < 2 {
            MapSearch::Exact
        } else {
            search
        };
        let (nearest, cell_nearest, graph, search_graph, verification) = match search {
            MapSearch::Exact => {
                let (n, l) = (volume.voxel_count() as u64, landmarks.len());
                progress.stage(&format!("nearest of {l} landmarks per voxel"), n);
                let nearest =
                    nearest_landmark_map_with(volume.attributes_slice(), &landmarks, progress);
                progress.stage(&format!("nearest of {l} landmarks per cell"), n);
                let cell_nearest = cell_centre_map_with(volume, &landmarks, progress);
                seconds.nearest = clock.elapsed().as_secs_f64();
                progress.stage("landmark graphs (brute force)", 0);
                let clock = Instant::now();
                let graph = LandmarkGraph::exact(&landmarks, graph_k);
                let search_graph = LandmarkGraph::diversified(
                    &landmarks,
                    DEFAULT_SEARCH_K,
                    DEFAULT_SEARCH_CANDIDATES,
                );
                seconds.graph = clock.elapsed().as_secs_f64();
                (nearest, cell_nearest, graph, search_graph, None)
            }
            MapSearch::Graph => {
                let found = searched_maps(
                    volume,
                    &landmarks,
                    best_influence.as_deref(),
                    graph_k,
                    (sp, known),
                    &mut seconds,
                    progress,
                );
                (
                    found.nearest,
                    found.cell_nearest,
                    found.graph,
                    found.search_graph,
                    Some(found.verification),
                )
            }
        };
        progress.finish();
        let max_influence = nearest.clone();
        let mut maps = Self {
            landmarks,
            nearest,
            cell_nearest,
            graph,
            search_graph,
            max_influence,
            fallback_voxels: 0,
            influence: None,
            seconds,
            search,
            verification,
            scope: MapScope::Full,
        };
        if let Some(best) = best_influence {
            maps.attach_influence(volume, influence, best, progress)?;
        }
        Ok(maps)
    }

    /// Only what 2D-position mode needs ([`MapScope::Positions`]): the rows of the landmarks
    /// whose voxels are `original_voxel` and every voxel's max-influence landmark from `best`
    /// (as [`chain_levels`] gives it, chained in `seconds`), the voxels no chain reached
    /// answered by brute force, as the full maps answer them. `None` when those voxels are
    /// too many for brute force ([`FALLBACK_EXACT_PAIRS`]): only the full maps' search
    /// answers them then.
    pub fn positions_only(
        volume: &Volume,
        original_voxel: &[u32],
        (best, seconds): (Vec<Option<u32>>, f64),
        progress: &dyn Progress,
    ) -> Result<Option<Self>, MappingError> {
        let landmarks = LandmarkSet::from_volume(volume, original_voxel)?;
        let empty_graph = || LandmarkGraph::from_parts(0, 0, Vec::new()).expect("empty fits");
        let mut maps = Self {
            landmarks,
            nearest: Vec::new(),
            cell_nearest: Vec::new(),
            graph: empty_graph(),
            search_graph: empty_graph(),
            max_influence: Vec::new(),
            fallback_voxels: 0,
            influence: None,
            seconds: MapSeconds::default(),
            search: MapSearch::Exact,
            verification: None,
            scope: MapScope::Positions,
        };
        if best.len() != volume.voxel_count() {
            return Err(MappingError::LengthMismatch {
                what: "influence rows vs voxels",
                expected: volume.voxel_count(),
                found: best.len(),
            });
        }
        let answered = maps.attach_influence(volume, None, best, progress)?;
        progress.finish();
        maps.seconds.influence += seconds;
        Ok(answered.then_some(maps))
    }

    /// The maps of the flat baseline, where every voxel is a landmark: each voxel is its own
    /// nearest and max-influence landmark, and both graphs are the first neighbours of the
    /// voxels' kNN graph `knn` (which the hierarchy already holds), so the cell backend
    /// searches it from a sample's corner voxels without an index built for it. Over 5.9 M
    /// voxels an HNSW index is hours on two cores.
    ///
    /// A voxel is its own nearest up to ties: a duplicate voxel of lower index is as near,
    /// and brute force, which breaks ties by index, names that one instead.
    pub fn flat(volume: &Volume, knn: &KnnGraph, graph_k: usize) -> Result<Self, MappingError> {
        let n = volume.voxel_count();
        if knn.n != n || knn.neighbours.len() != n * knn.k {
            return Err(MappingError::LengthMismatch {
                what: "kNN graph rows vs voxels",
                expected: n,
                found: knn.n,
            });
        }
        let clock = Instant::now();
        let every: Vec<u32> = (0..n as u32).collect();
        let landmarks = LandmarkSet::from_volume(volume, &every)?;
        let nearest_s = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let graph = LandmarkGraph::nearest_of(&knn.neighbours, knn.k, graph_k);
        let search_graph = LandmarkGraph::nearest_of(&knn.neighbours, knn.k, DEFAULT_SEARCH_K);
        let graph_s = clock.elapsed().as_secs_f64();
        Ok(Self {
            landmarks,
            nearest: every.clone(),
            cell_nearest: Vec::new(),
            graph,
            search_graph,
            max_influence: every,
            fallback_voxels: 0,
            influence: None,
            seconds: MapSeconds {
                nearest: nearest_s,
                graph: graph_s,
                influence: 0.0,
            },
            search: MapSearch::Exact,
            verification: None,
            scope: MapScope::Full,
        })
    }

    /// An error unless every map is built: what the searched backends need.
    pub fn check_full(&self) -> Result<(), MappingError> {
        match self.scope {
            MapScope::Full => Ok(()),
            MapScope::Positions => Err(MappingError::PositionsOnly),
        }
    }

    /// True when every map is built ([`MapScope::Full`]).
    pub fn is_full(&self) -> bool {
        self.scope == MapScope::Full
    }

    /// True when the maps hold every cell centre's nearest landmark (brute-force maps do;
    /// graph-searched maps only with [`MapSearchParams::cell_beam`] above 0).
    pub fn has_cell_centres(&self) -> bool {
        !self.cell_nearest.is_empty()
    }

    /// Sets the max-influence map (and the kept influence map) from `influence` and its
    /// per-voxel strongest landmarks `best` ([`InfluenceMap::max_influence`]).
    /// The rows no chain reached take their exact nearest landmark while they are few
    /// ([`exact_fallbacks`]), else their searched one; false (and nothing set) when they are
    /// many and no searched one is at hand ([`MapScope::Positions`]).
    fn attach_influence(
        &mut self,
        volume: &Volume,
        influence: Option<InfluenceMap>,
        best: Vec<Option<u32>>,
        progress: &dyn Progress,
    ) -> Result<bool, MappingError> {
        let clock = Instant::now();
        if let Some(influence) = &influence {
            if influence.rows.ncols != self.landmarks.len() {
                return Err(MappingError::LengthMismatch {
                    what: "influence columns vs landmarks",
                    expected: self.landmarks.len(),
                    found: influence.rows.ncols,
                });
            }
        }
        if let Some(&Some(beyond)) = best
            .iter()
            .find(|b| b.is_some_and(|l| l as usize >= self.landmarks.len()))
        {
            return Err(MappingError::LengthMismatch {
                what: "max-influence landmark vs landmarks",
                expected: self.landmarks.len(),
                found: beyond as usize,
            });
        }
        // An empty chain (no walk reached the level) is exactly a voxel without a strongest
        // landmark.
        self.fallback_voxels = best.iter().filter(|b| b.is_none()).count();
        // Brute-force maps hold the exact answers already.
        let exact = self.search == MapSearch::Exact && self.nearest.len() == best.len();
        let answers = (!exact)
            .then(|| exact_fallbacks(volume, &self.landmarks, &best, progress))
            .flatten();
        self.max_influence = match answers {
            Some(answers) => {
                let mut filled: Vec<u32> = best.iter().map(|b| b.unwrap_or(0)).collect();
                answers
                    .into_iter()
                    .for_each(|(r, l)| filled[r as usize] = l);
                filled
            }
            None if self.nearest.len() == best.len() => fill_max_influence(best, &self.nearest)?,
            None => return Ok(false),
        };
        self.influence = influence;
        self.seconds.influence = clock.elapsed().as_secs_f64();
        Ok(true)
    }

    /// Per-voxel 2D positions under `rule`. [`PositionRule::WeightedAverage`] needs the
    /// influence map; maps built without one use the max-influence (= nearest) rule.
    pub fn positions(
        &self,
        embedding: &[[f32; 2]],
        rule: PositionRule,
    ) -> Result<Vec<[f32; 2]>, MappingError> {
        check_embedding(embedding, self.landmarks.len())?;
        match (rule, &self.influence) {
            (PositionRule::WeightedAverage, Some(inf)) => {
                weighted_positions(inf, &self.nearest, embedding)
            }
            _ => voxel_positions(&self.max_influence, embedding),
        }
    }

    /// The exact backend over this level.
    pub fn exact(&self) -> ExactBackend<'_> {
        ExactBackend::new(&self.landmarks)
    }

    /// The cell backend over this level (fails only if the public fields were edited into
    /// disagreement).
    pub fn cell(&self, params: CellParams) -> Result<CellBackend<'_>, MappingError> {
        self.check_full()?;
        CellBackend::new(
            &self.landmarks,
            &self.nearest,
            self.has_cell_centres().then_some(&self.cell_nearest[..]),
            &self.search_graph,
            params,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dr::NoProgress;
    use crate::mapping::brute::nearest_landmark_map;
    use crate::volume::phantom::{generate, PhantomParams};

    /// The flat baseline's maps: identity maps, the kNN graph's first columns as graphs, and a
    /// kNN graph of another volume refused.
    #[test]
    fn flat_maps_name_every_voxel_its_own_landmark_and_search_the_knn_graph() {
        let volume = generate(&PhantomParams {
            dims: [9, 8, 7],
            channels: 4,
            seed: 2,
        })
        .unwrap();
        let n = volume.voxel_count();
        let (knn, _, _) = knn::build(
            volume.attributes_slice(),
            volume.channel_count(),
            Some(volume.dims()),
            &KnnParams {
                k: 20,
                ..KnnParams::default()
            },
            &NoProgress,
        );
        let maps = LevelMaps::flat(&volume, &knn, 8).unwrap();
        let every: Vec<u32> = (0..n as u32).collect();
        assert_eq!((&maps.nearest, &maps.max_influence), (&every, &every));
        assert_eq!(maps.landmarks.len(), n);
        assert_eq!(
            maps.graph.neighbours(5),
            &knn.neighbours[5 * 20..5 * 20 + 8]
        );
        assert_eq!(
            maps.search_graph.k(),
            20,
            "the search graph keeps what the kNN graph has"
        );
        assert!(maps.cell(CellParams::default()).is_ok());
        // A graph of another volume is refused.
        let mut short = knn.clone();
        short.n -= 1;
        short.neighbours.truncate(short.n * short.k);
        assert!(matches!(
            LevelMaps::flat(&volume, &short, 8),
            Err(MappingError::LengthMismatch { .. })
        ));
    }

    /// A grid pass that skips the rows whose block the pass before left alone gives the maps
    /// of a pass over every row, pass after pass.
    #[test]
    fn grid_passes_over_moved_blocks_equal_passes_over_every_row() {
        let volume = generate(&PhantomParams {
            dims: [11, 9, 7],
            channels: 5,
            seed: 4,
        })
        .unwrap();
        let rows = volume.voxel_count() as u32;
        let on: Vec<u32> = (0..rows).step_by(7).collect();
        let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
        let landmarks = LandmarkSet::new(attrs, d, &on).unwrap();
        // Every fifth answer wrong, some unanswered: several passes have work to do.
        let start: Vec<u32> = nearest_landmark_map(attrs, &landmarks)
            .iter()
            .enumerate()
            .map(|(v, &a)| match v % 5 {
                0 => (a + 3) % landmarks.len() as u32,
                1 if v % 3 == 0 => listed::NONE,
                _ => a,
            })
            .collect();
        let (mut full, mut skipping) = (start.clone(), start);
        let mut moved: Option<Vec<bool>> = None;
        let mut changed_any = false;
        for pass in 0..4 {
            let (all, all_changed) =
                listed::polish_with_grid_neighbours(&volume, &landmarks, &full, None, &NoProgress);
            let (some, some_changed) = listed::polish_with_grid_neighbours(
                &volume,
                &landmarks,
                &skipping,
                moved.as_deref(),
                &NoProgress,
            );
            assert_eq!(all, some, "pass {pass}");
            assert_eq!(all_changed, some_changed, "pass {pass}");
            changed_any |= all_changed.contains(&true);
            (full, skipping, moved) = (all, some, Some(some_changed));
        }
        assert!(changed_any, "the passes had answers to change");
    }

    /// Answers two hops deep are kept only when, after their descent, they pass the sampled
    /// check: exact answers pass; wrong answers on a graph with no edges (so the descent cannot
    /// lead them on) fail, and the caller searches instead; on a graph with edges the descent
    /// leads them to the nearest landmarks and they pass.
    #[test]
    fn answers_two_hops_deep_are_checked_after_their_descent() {
        let volume = generate(&PhantomParams {
            dims: [12, 10, 8],
            channels: 6,
            seed: 3,
        })
        .unwrap();
        let rows = volume.voxel_count() as u32;
        let on: Vec<u32> = (0..rows).step_by(9).collect();
        let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
        let landmarks = LandmarkSet::new(attrs, d, &on).unwrap();
        let exact = nearest_landmark_map(attrs, &landmarks);
        let connected = LandmarkGraph::exact(&landmarks, 8);
        let unconnected = LandmarkGraph::from_parts(0, landmarks.len(), Vec::new()).unwrap();
        let finish = |answers: Vec<u32>, graph: &LandmarkGraph, deep: Option<usize>| {
            let sp = MapSearchParams::default();
            let answers = (answers, 0, Vec::new());
            finish_listed_answers(
                &volume,
                &landmarks,
                graph,
                None,
                answers,
                deep,
                sp,
                &NoProgress,
            )
        };
        assert_eq!(
            finish(exact.clone(), &unconnected, Some(DEEP_BEAM)),
            Some(exact.clone())
        );
        // Each answer one graph edge off its nearest landmark: near, and wrong everywhere.
        let wrong: Vec<u32> = exact
            .iter()
            .map(|&a| connected.neighbours(a as usize)[0])
            .collect();
        assert!(wrong.iter().zip(&exact).all(|(w, a)| w != a));
        assert_eq!(finish(wrong.clone(), &unconnected, Some(DEEP_BEAM)), None);
        // One hop deep, the check came before (checked_listed_answers): nothing is refused here.
        assert!(finish(wrong.clone(), &unconnected, None).is_some());
        // With edges the descent leads the wrong answers to the nearest landmarks.
        let led = finish(wrong, &connected, Some(SPARSE_DEEP_BEAM)).expect("passes the check");
        let same = led.iter().zip(&exact).filter(|(a, b)| a == b).count();
        assert!(same as f64 >= listed::LISTS_MIN_AGREEMENT * exact.len() as f64);
    }
}
