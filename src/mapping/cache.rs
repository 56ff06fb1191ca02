//! Saving and loading a level's maps, under the hierarchy cache's rules
//! ([`crate::dr::cache`]): versioned, keyed by the hierarchy (so by the data, the mask and the
//! hierarchy parameters), the level and the map parameters, checksummed, written atomically,
//! and checked for consistency on load, so that a damaged or stale file is rebuilt rather
//! than trusted. A level's maps take minutes at real sizes and are the same every time.
//!
//! Payload: map parameters (JSON), per-row nearest and max-influence landmarks, per-cell
//! nearest landmarks, the landmark graph and the search graph, the fallback count and the
//! build report (JSON). Only maps without a kept influence map are cached (the chained
//! influence rows are needed by the weighted-average positions alone and are large); the
//! landmark rows are rebuilt from the volume, which is cheap.

use super::graph::LandmarkGraph;
use super::{LandmarkSet, LevelMaps, MapSearch, MapSeconds, MapVerification};
use crate::dr::cache::{
    get_json, get_slice, get_u64, put_json, put_slice, put_u64, read_file, write_file, CacheError,
    PayloadReader, FORMAT_VERSION,
};
use crate::volume::Volume;
use std::path::{Path, PathBuf};

const MAPS_MAGIC: &[u8; 8] = b"HSNEMAP\0";
/// Bumped whenever the maps' layout or how they are computed changes.
const MAPS_VERSION: u32 = 8;

/// The parameters a level's maps are built with, part of their key.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapParams {
    /// The level (1-based).
    pub level: usize,
    /// Influence threshold of the max-influence chain.
    pub threshold: f32,
    /// Neighbours per landmark of the landmark graph.
    pub graph_k: usize,
}

/// The cache key of the maps made with `params` from the hierarchy cached under
/// `hierarchy_key`.
pub fn maps_key(hierarchy_key: u64, params: &MapParams) -> u64 {
    finish_key(
        hierarchy_key,
        key_hasher(hierarchy_key, params),
        MAPS_VERSION,
    )
}

/// A key's hasher, fed the hierarchy's key and `params` as JSON.
fn key_hasher(hierarchy_key: u64, params: &impl serde::Serialize) -> crc32fast::Hasher {
    let mut h = crc32fast::Hasher::new();
    h.update(&hierarchy_key.to_le_bytes());
    h.update(
        serde_json::to_string(params)
            .expect("params serialise")
            .as_bytes(),
    );
    h
}

/// The key from `h` once it is fed `version` and the file format's: the hierarchy key's high
/// half (files of one hierarchy sort together), the checksum as the low half.
fn finish_key(hierarchy_key: u64, mut h: crc32fast::Hasher, version: u32) -> u64 {
    h.update(&version.to_le_bytes());
    h.update(&FORMAT_VERSION.to_le_bytes());
    (hierarchy_key & 0xffff_ffff_0000_0000) | h.finalize() as u64
}

/// The file of level `level`'s maps under `key` in `dir`.
pub fn maps_path_for(dir: &Path, level: usize, key: u64) -> PathBuf {
    dir.join(format!("maps-level{level}-{key:016x}.hsne"))
}

/// Saves `maps` (built with `params`, without a kept influence map) under `key`.
pub fn save_maps(
    maps: &LevelMaps,
    params: &MapParams,
    key: u64,
    path: &Path,
) -> Result<(), CacheError> {
    if maps.influence.is_some() {
        return Err(CacheError::Corrupt {
            path: path.to_path_buf(),
            why: "maps with a kept influence map are not cached".into(),
        });
    }
    if !maps.is_full() {
        return Err(CacheError::Corrupt {
            path: path.to_path_buf(),
            why: "maps for 2D-position mode only are not cached (the chains they come from are)"
                .into(),
        });
    }
    write_file(path, MAPS_MAGIC, key, |w| {
        put_json(w, params)?;
        put_slice(w, &maps.nearest)?;
        put_slice(w, &maps.cell_nearest)?;
        put_slice(w, &maps.max_influence)?;
        for g in [&maps.graph, &maps.search_graph] {
            put_u64(w, g.k() as u64)?;
            put_u64(w, g.len() as u64)?;
            put_slice(w, g.as_slice())?;
        }
        put_u64(w, maps.fallback_voxels as u64)?;
        put_json(w, &(maps.seconds, maps.search, maps.verification))
    })
}

/// Loads the maps saved under `key` for the landmarks `original_voxel` of `volume`, checking
/// that every array fits the volume and the level before returning them.
pub fn load_maps(
    volume: &Volume,
    original_voxel: &[u32],
    params: &MapParams,
    key: u64,
    path: &Path,
) -> Result<LevelMaps, CacheError> {
    let corrupt = |why: String| CacheError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    let landmarks = LandmarkSet::from_volume(volume, original_voxel)
        .map_err(|e| corrupt(format!("the level's landmarks: {e}")))?;
    let parsed = read_file(path, MAPS_MAGIC, key, read_payload)?;
    let (stored, nearest, cell_nearest, max_influence, graphs, fallback, report) = parsed;
    if stored != *params {
        return Err(CacheError::Stale {
            path: path.to_path_buf(),
            why: format!("maps made with {stored:?}, asked for {params:?}"),
        });
    }
    let l = landmarks.len();
    let rows = volume.voxel_count();
    let cells = volume.grid_voxel_count();
    // Maps without cell centres store none.
    let cells = if cell_nearest.is_empty() { 0 } else { cells };
    for (what, v, n) in [
        ("nearest landmarks", &nearest, rows),
        ("max-influence landmarks", &max_influence, rows),
        ("per-cell landmarks", &cell_nearest, cells),
    ] {
        if v.len() != n {
            return Err(corrupt(format!("{} {what} for {n}", v.len())));
        }
        if v.iter().any(|&id| id as usize >= l) {
            return Err(corrupt(format!("{what} beyond the level's {l} landmarks")));
        }
    }
    let [graph, search_graph] = graphs.map(|(k, n, neighbours)| {
        if n != l {
            return Err(corrupt(format!("a graph of {n} rows for {l} landmarks")));
        }
        LandmarkGraph::from_parts(k, n, neighbours).map_err(corrupt)
    });
    let (seconds, search, verification) = report;
    Ok(LevelMaps {
        landmarks,
        nearest,
        cell_nearest,
        graph: graph?,
        search_graph: search_graph?,
        max_influence,
        fallback_voxels: fallback,
        influence: None,
        seconds,
        search,
        verification,
        scope: crate::mapping::MapScope::Full,
    })
}

type Graph = (usize, usize, Vec<u32>);
type Payload = (
    MapParams,
    Vec<u32>,
    Vec<u32>,
    Vec<u32>,
    [Graph; 2],
    usize,
    (MapSeconds, MapSearch, Option<MapVerification>),
);

fn read_payload(r: &mut PayloadReader, limit: u64) -> std::io::Result<Payload> {
    let params = get_json(r, limit)?;
    let nearest = get_slice(r, limit)?;
    let cell_nearest = get_slice(r, limit)?;
    let max_influence = get_slice(r, limit)?;
    let mut graph = || -> std::io::Result<Graph> {
        let k = get_u64(r)? as usize;
        let n = get_u64(r)? as usize;
        Ok((k, n, get_slice(r, limit)?))
    };
    let graphs = [graph()?, graph()?];
    let fallback = get_u64(r)? as usize;
    let report = get_json(r, limit)?;
    Ok((
        params,
        nearest,
        cell_nearest,
        max_influence,
        graphs,
        fallback,
        report,
    ))
}

const CHAIN_MAGIC: &[u8; 8] = b"HSNECHN\0";
/// Bumped whenever how the chain is computed changes.
const CHAIN_VERSION: u32 = 1;
/// How a voxel whose chain is empty is stored.
const NO_LANDMARK: u32 = u32::MAX;

/// The cache key of level `level`'s chained max-influence landmarks (influence threshold
/// `threshold`) from the hierarchy cached under `hierarchy_key`.
pub fn chain_key(hierarchy_key: u64, level: usize, threshold: f32) -> u64 {
    let mut h = crc32fast::Hasher::new();
    h.update(&hierarchy_key.to_le_bytes());
    h.update(&(level as u64).to_le_bytes());
    h.update(&threshold.to_le_bytes());
    h.update(&CHAIN_VERSION.to_le_bytes());
    h.update(&FORMAT_VERSION.to_le_bytes());
    (hierarchy_key & 0xffff_ffff_0000_0000) | h.finalize() as u64
}

/// The file of level `level`'s chained max-influence landmarks under `key` in `dir`.
pub fn chain_path_for(dir: &Path, level: usize, key: u64) -> PathBuf {
    dir.join(format!("chain-level{level}-{key:016x}.hsne"))
}

/// Saves every voxel's max-influence landmark on `level` (`None` where its chain is empty),
/// chained with `threshold`, under `key`. A voxel's chain to a coarse level passes through
/// every finer one, so the level maps of one level leave these of all the levels below:
/// at the thesis size they spare a later level its chain (minutes).
pub fn save_chain(
    best: &[Option<u32>],
    level: usize,
    threshold: f32,
    key: u64,
    path: &Path,
) -> Result<(), CacheError> {
    let stored: Vec<u32> = best.iter().map(|b| b.unwrap_or(NO_LANDMARK)).collect();
    write_file(path, CHAIN_MAGIC, key, |w| {
        put_json(w, &(level, threshold))?;
        put_slice(w, &stored)
    })
}

/// Loads level `level`'s chained max-influence landmarks saved under `key`, checking that
/// there is one per row of `volume` and that each is one of the level's `landmarks`.
pub fn load_chain(
    volume: &Volume,
    landmarks: usize,
    (level, threshold): (usize, f32),
    key: u64,
    path: &Path,
) -> Result<Vec<Option<u32>>, CacheError> {
    let (stored, best) = read_file(path, CHAIN_MAGIC, key, |r, limit| {
        let stored: (usize, f32) = get_json(r, limit)?;
        Ok((stored, get_slice::<u32>(r, limit)?))
    })?;
    if stored != (level, threshold) {
        return Err(CacheError::Stale {
            path: path.to_path_buf(),
            why: format!(
                "a chain to level {} with threshold {}, asked for level {level} with {threshold}",
                stored.0, stored.1
            ),
        });
    }
    let corrupt = |why: String| CacheError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    if best.len() != volume.voxel_count() {
        return Err(corrupt(format!(
            "{} chained landmarks for {} rows",
            best.len(),
            volume.voxel_count()
        )));
    }
    if best
        .iter()
        .any(|&l| l != NO_LANDMARK && l as usize >= landmarks)
    {
        return Err(corrupt(format!(
            "chained landmarks beyond the level's {landmarks}"
        )));
    }
    Ok(best
        .into_iter()
        .map(|l| (l != NO_LANDMARK).then_some(l))
        .collect())
}

const SETS_MAGIC: &[u8; 8] = b"HSNESET\0";
/// Bumped whenever the sets' layout or how they are built changes.
const SETS_VERSION: u32 = 2;

/// The cache key of the cell-exact sets built with `params` over `maps` (a level's full maps:
/// the sets' references) of the hierarchy cached under `hierarchy_key`. The maps' content (their
/// landmarks and per-voxel and per-cell nearest landmarks) is hashed, not their level number,
/// so that any landmark set (a drill-down's too) has its own key.
pub fn cell_sets_key(
    hierarchy_key: u64,
    maps: &LevelMaps,
    params: &crate::mapping::CellExactParams,
) -> u64 {
    let mut h = key_hasher(hierarchy_key, params);
    h.update(&(maps.landmarks.len() as u64).to_le_bytes());
    h.update(bytemuck::cast_slice(maps.landmarks.original_voxel()));
    h.update(bytemuck::cast_slice(&maps.nearest));
    h.update(bytemuck::cast_slice(&maps.cell_nearest));
    finish_key(hierarchy_key, h, SETS_VERSION)
}

/// The file of the cell-exact sets under `key` in `dir`.
pub fn cell_sets_path_for(dir: &Path, key: u64) -> PathBuf {
    dir.join(format!("cellsets-{key:016x}.hsne"))
}

/// Saves the sets `sets` holds (built or given so far) under `key`.
pub fn save_cell_sets(
    sets: &crate::mapping::CellExactSets,
    key: u64,
    path: &Path,
) -> Result<(), CacheError> {
    let mut cells = Vec::new();
    let mut offsets = vec![0u64];
    let mut ids = Vec::new();
    for (cell, set) in sets.built_sets() {
        cells.push(cell);
        ids.extend_from_slice(set);
        offsets.push(ids.len() as u64);
    }
    write_file(path, SETS_MAGIC, key, |w| {
        put_json(w, &sets.params())?;
        put_u64(w, sets.cells() as u64)?;
        put_slice(w, &cells)?;
        put_slice(w, &offsets)?;
        put_slice(w, &ids)
    })
}

/// Loads the cell-exact sets saved under `key` for a grid of `cells` cells and a level of
/// `landmarks` landmarks, built with `params`, checking every set against them.
pub fn load_cell_sets(
    (cells, landmarks): (usize, usize),
    params: &crate::mapping::CellExactParams,
    key: u64,
    path: &Path,
) -> Result<crate::mapping::CellExactSets, CacheError> {
    let corrupt = |why: String| CacheError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    type SetsPayload = (
        crate::mapping::CellExactParams,
        u64,
        Vec<u32>,
        Vec<u64>,
        Vec<u32>,
    );
    let (stored, stored_cells, built, offsets, ids): SetsPayload =
        read_file(path, SETS_MAGIC, key, |r, limit| {
            Ok((
                get_json(r, limit)?,
                get_u64(r)?,
                get_slice(r, limit)?,
                get_slice(r, limit)?,
                get_slice(r, limit)?,
            ))
        })?;
    if stored != *params || stored_cells != cells as u64 {
        return Err(CacheError::Stale {
            path: path.to_path_buf(),
            why: format!(
                "sets of {stored_cells} cells made with {stored:?}, asked for {cells} with \
                 {params:?}"
            ),
        });
    }
    if offsets.len() != built.len() + 1
        || offsets.first() != Some(&0)
        || offsets.last() != Some(&(ids.len() as u64))
        || offsets.windows(2).any(|w| w[0] > w[1])
    {
        return Err(corrupt(format!(
            "{} set offsets for {} sets of {} entries",
            offsets.len(),
            built.len(),
            ids.len()
        )));
    }
    if let Some(&bad) = ids.iter().find(|&&l| l as usize >= landmarks) {
        return Err(corrupt(format!(
            "landmark {bad} in a set, beyond the level's {landmarks}"
        )));
    }
    let sets = built.iter().zip(offsets.windows(2)).map(|(&cell, w)| {
        (
            cell,
            ids[w[0] as usize..w[1] as usize]
                .to_vec()
                .into_boxed_slice(),
        )
    });
    crate::mapping::CellExactSets::with_built(cells, *params, sets)
        .map_err(|e| corrupt(e.to_string()))
}
