//! The per-level maps (METHOD.md section 4): nearest landmark of every voxel, the landmark
//! kNN graph, the max-influence landmark of every voxel and the 2D positions derived from it.

use super::{
    interpolate, sq_dist, CellBackend, CellParams, ExactBackend, LandmarkSet, MappingError,
    VoxelGrid,
};
use crate::dr::hsne::LandmarkLevel;
use crate::dr::influence::{influence_map, InfluenceMap};
use crate::volume::Volume;
use rayon::prelude::*;
use std::time::Instant;

/// Neighbours per landmark in the exact landmark kNN graph ([`LevelMaps::graph`]).
pub const DEFAULT_GRAPH_K: usize = 16;
/// Neighbours per landmark in the cell backend's search graph
/// ([`LevelMaps::search_graph`]): with a candidate list of 8 the smallest that reaches 99 %
/// sample agreement on the 64³ phantom (measurements in the cell backend's documentation).
pub const DEFAULT_SEARCH_K: usize = 32;
/// Exact nearest neighbours the search graph's lists are chosen from.
pub const DEFAULT_SEARCH_CANDIDATES: usize = 96;

/// The exact nearest landmark (Euclidean in attribute space, ties to the lower index) of every
/// voxel of the N × `channels` block `attributes`, by parallel brute force.
pub fn nearest_landmark_map(attributes: &[f32], landmarks: &LandmarkSet) -> Vec<u32> {
    let d = landmarks.channels();
    attributes
        .par_chunks_exact(d)
        .map_init(
            || vec![0.0f32; landmarks.stride()],
            |q, x| {
                landmarks.pad_into(x, q);
                landmarks.nearest(q).0
            },
        )
        .collect()
}

/// The exact nearest landmark of the centre of every trilinear cell, indexed by the cell's
/// first corner (its voxel of smallest x, y, z; [`super::CellContext::corners`]`[0]`). The
/// centre's attributes are the average of the eight corners, computed exactly as the renderer
/// interpolates. This is the cell backend's extra candidate: in noisy data the corners'
/// nearest landmarks are scattered, while a sample, an average of corners, lies nearer the
/// local mean, which the centre's nearest landmark stands for.
pub fn cell_centre_map(volume: &Volume, landmarks: &LandmarkSet) -> Vec<u32> {
    let grid = VoxelGrid::new(volume.dims());
    let [x, y, _] = volume.dims();
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    (0..volume.voxel_count())
        .into_par_iter()
        .map_init(
            || vec![0.0f32; landmarks.stride()],
            |q, v| {
                let p = [(v % x) as f32, ((v / x) % y) as f32, (v / (x * y)) as f32];
                let ctx = grid.context(p.map(|c| c + 0.5));
                interpolate(attrs, d, &ctx, q);
                landmarks.nearest(q).0
            },
        )
        .collect()
}

/// Exact k-nearest-neighbour lists between landmarks (self excluded, nearest first).
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkGraph {
    k: usize,
    rows: usize,
    /// L × k, row `l` lists landmark `l`'s neighbours.
    neighbours: Vec<u32>,
}

impl LandmarkGraph {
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
                let mut kept: Vec<u32> = Vec::with_capacity(k);
                let mut dropped: Vec<u32> = Vec::new();
                for &c in &near {
                    if kept.len() == k {
                        break;
                    }
                    let dc = sq_dist(landmarks.row(l), landmarks.row(c as usize));
                    let blocked = kept.iter().any(|&s| {
                        sq_dist(landmarks.row(s as usize), landmarks.row(c as usize)) < dc
                    });
                    if blocked {
                        dropped.push(c);
                    } else {
                        kept.push(c);
                    }
                }
                let fill = k - kept.len();
                kept.extend(dropped.into_iter().take(fill));
                kept
            })
            .collect();
        Self {
            k,
            rows: landmarks.len(),
            neighbours,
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

/// The max-influence landmark of every voxel; voxels whose influence row is empty fall back
/// to their nearest landmark `nearest[v]`.
pub fn max_influence_map(
    influence: &InfluenceMap,
    nearest: &[u32],
) -> Result<Vec<u32>, MappingError> {
    if influence.rows.nrows() != nearest.len() {
        return Err(MappingError::LengthMismatch {
            what: "influence rows vs voxels",
            expected: nearest.len(),
            found: influence.rows.nrows(),
        });
    }
    Ok(influence
        .max_influence()
        .into_iter()
        .zip(nearest)
        .map(|(m, &n)| m.unwrap_or(n))
        .collect())
}

/// How a voxel gets its 2D position for the 2D-position renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionRule {
    /// The embedding position of its max-influence landmark (the thesis's renderer).
    #[default]
    MaxInfluence,
    /// Σ influence × position over its influence row (the thesis's discussed alternative).
    WeightedAverage,
}

fn check_embedding(embedding: &[[f32; 2]], landmarks: usize) -> Result<(), MappingError> {
    if embedding.len() != landmarks {
        return Err(MappingError::LengthMismatch {
            what: "embedding positions vs landmarks",
            expected: landmarks,
            found: embedding.len(),
        });
    }
    Ok(())
}

/// Each voxel at the embedding position of its landmark `landmark_of[v]`.
pub fn voxel_positions(
    landmark_of: &[u32],
    embedding: &[[f32; 2]],
) -> Result<Vec<[f32; 2]>, MappingError> {
    landmark_of
        .par_iter()
        .map(|&l| {
            embedding
                .get(l as usize)
                .copied()
                .ok_or(MappingError::IndexOutOfRange {
                    what: "voxel's landmark in the embedding",
                    index: l as usize,
                    len: embedding.len(),
                })
        })
        .collect()
}

/// Each voxel at Σ influence × position over its (normalised) influence row; voxels with an
/// empty row sit at their nearest landmark's position.
pub fn weighted_positions(
    influence: &InfluenceMap,
    nearest: &[u32],
    embedding: &[[f32; 2]],
) -> Result<Vec<[f32; 2]>, MappingError> {
    check_embedding(embedding, influence.rows.ncols)?;
    if influence.rows.nrows() != nearest.len() {
        return Err(MappingError::LengthMismatch {
            what: "influence rows vs voxels",
            expected: nearest.len(),
            found: influence.rows.nrows(),
        });
    }
    let fallback = voxel_positions(nearest, embedding)?;
    Ok((0..nearest.len())
        .into_par_iter()
        .map(|v| {
            let (cols, vals) = influence.rows.row(v);
            let sum: f64 = vals.iter().map(|&w| w as f64).sum();
            if sum <= 0.0 {
                return fallback[v];
            }
            let mut p = [0.0f64; 2];
            for (&l, &w) in cols.iter().zip(vals) {
                let e = embedding[l as usize];
                p[0] += w as f64 * e[0] as f64;
                p[1] += w as f64 * e[1] as f64;
            }
            // Rows are normalised already; dividing again only absorbs rounding.
            [(p[0] / sum) as f32, (p[1] / sum) as f32]
        })
        .collect())
}

/// `ceil(voxels / step)` voxel indices 0, step, 2·step, …: a synthetic landmark set for timing
/// NN queries without building a hierarchy. Not an HSNE level: its landmarks are spread
/// evenly over the grid, not over the data's structure.
pub fn every_nth_voxel(voxels: usize, step: usize) -> Vec<u32> {
    (0..voxels).step_by(step.max(1)).map(|v| v as u32).collect()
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
    /// Nearest landmark (attribute space) of every voxel.
    pub nearest: Vec<u32>,
    /// Nearest landmark of every trilinear cell's centre ([`cell_centre_map`]).
    pub cell_nearest: Vec<u32>,
    /// Exact landmark kNN graph (`graph_k` neighbours).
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
        let clock = Instant::now();
        let influence = influence_map(levels, level, threshold);
        let seconds = clock.elapsed().as_secs_f64();
        let mut maps = Self::build(volume, &levels[level - 1].original_voxel, None, graph_k)?;
        maps.attach_influence(influence)?;
        maps.seconds.influence += seconds;
        Ok(maps)
    }

    /// The maps of the landmarks whose voxels are `original_voxel`; without `influence` the
    /// max-influence map is the nearest-landmark map.
    pub fn build(
        volume: &Volume,
        original_voxel: &[u32],
        influence: Option<InfluenceMap>,
        graph_k: usize,
    ) -> Result<Self, MappingError> {
        let mut seconds = MapSeconds::default();
        let clock = Instant::now();
        let landmarks = LandmarkSet::from_volume(volume, original_voxel)?;
        let nearest = nearest_landmark_map(volume.attributes_slice(), &landmarks);
        let cell_nearest = cell_centre_map(volume, &landmarks);
        seconds.nearest = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let graph = LandmarkGraph::exact(&landmarks, graph_k);
        let search_graph =
            LandmarkGraph::diversified(&landmarks, DEFAULT_SEARCH_K, DEFAULT_SEARCH_CANDIDATES);
        seconds.graph = clock.elapsed().as_secs_f64();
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
        };
        if let Some(inf) = influence {
            maps.attach_influence(inf)?;
        }
        Ok(maps)
    }

    /// Sets the max-influence map (and the kept influence map) from `influence`.
    fn attach_influence(&mut self, influence: InfluenceMap) -> Result<(), MappingError> {
        let clock = Instant::now();
        if influence.rows.ncols != self.landmarks.len() {
            return Err(MappingError::LengthMismatch {
                what: "influence columns vs landmarks",
                expected: self.landmarks.len(),
                found: influence.rows.ncols,
            });
        }
        self.max_influence = max_influence_map(&influence, &self.nearest)?;
        let rows = &influence.rows.row_ptr;
        self.fallback_voxels = rows.windows(2).filter(|w| w[0] == w[1]).count();
        self.influence = Some(influence);
        self.seconds.influence = clock.elapsed().as_secs_f64();
        Ok(())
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
        CellBackend::new(
            &self.landmarks,
            &self.nearest,
            Some(&self.cell_nearest),
            &self.search_graph,
            params,
        )
    }
}
