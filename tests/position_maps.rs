//! Maps for 2D-position mode only: `preprocess` leaves every level's chain in the store, a
//! level's first visit in position mode then searches nothing, and what it gives is the full
//! maps' max-influence landmark bit for bit, the voxels no chain reached included.

mod common;

use hsne_volume::dr::influence::DEFAULT_THRESHOLD;
use hsne_volume::dr::{HierarchyParams, NoProgress, Progress};
use hsne_volume::mapping::{chain_levels, CellParams, LevelMaps, MapScope, MappingError};
use hsne_volume::pipeline::hierarchy::load_or_build;
use hsne_volume::pipeline::maps::{chain_every_level, load_or_build_position_maps};
use hsne_volume::pipeline::store::Store;
use hsne_volume::pipeline::{load_or_build_maps, Backend, Loaded, PreparedBackend};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{AutoMask, Volume};
use std::sync::Mutex;

/// Records stage names.
#[derive(Default)]
struct Stages(Mutex<Vec<String>>);

impl Progress for Stages {
    fn stage(&self, name: &str, _total: u64) {
        self.0.lock().unwrap().push(name.to_string());
    }
    fn advance(&self, _units: u64) {}
}

impl Stages {
    fn any(&self, part: &str) -> bool {
        self.0.lock().unwrap().iter().any(|s| s.contains(part))
    }
}

fn phantom() -> Volume {
    generate(&PhantomParams {
        dims: [14, 12, 10],
        channels: 6,
        seed: 11,
    })
    .unwrap()
}

fn masked() -> Volume {
    let v = common::padded_phantom();
    let inside = AutoMask::Minimum.inside(v.attributes_slice(), v.channel_count());
    v.with_mask(&inside).unwrap()
}

fn hierarchy(volume: &Volume, store: &Store) -> Loaded {
    let mut p = HierarchyParams::default();
    p.hsne.scales = 3;
    load_or_build(volume, &p, store, &NoProgress).unwrap()
}

#[test]
fn after_preprocess_chains_every_level_position_mode_chains_and_searches_nothing() {
    for volume in [phantom(), masked()] {
        let dir = common::tempdir();
        let store = Store::new(Some(dir.path().to_path_buf()), false);
        let loaded = hierarchy(&volume, &store);
        let top = loaded.hierarchy.levels.len();
        assert!(top >= 2, "the phantom has {top} landmark levels");
        let first = chain_every_level(&volume, &loaded, &NoProgress).unwrap();
        assert_eq!((first.levels, first.cached), (top, false));
        let again = chain_every_level(&volume, &loaded, &NoProgress).unwrap();
        assert!(again.cached, "the second call finds every chain stored");
        for level in 1..=top {
            let stages = Stages::default();
            let positions = load_or_build_position_maps(&volume, &loaded, level, &stages).unwrap();
            assert_eq!(positions.scope, MapScope::Positions);
            assert!(
                !stages.any("chaining") && !stages.any("graph") && !stages.any("per cell"),
                "level {level}: {:?}",
                stages.0.lock().unwrap()
            );
            // The full maps give the same max-influence landmark to every voxel.
            let full = load_or_build_maps(&volume, &loaded, level, &NoProgress).unwrap();
            assert!(full.is_full());
            assert_eq!(positions.max_influence, full.max_influence, "level {level}");
            assert_eq!(positions.fallback_voxels, full.fallback_voxels);
            assert_eq!(
                positions.landmarks.original_voxel(),
                full.landmarks.original_voxel()
            );
            // Once the full maps are stored, position mode loads them.
            let stored = load_or_build_position_maps(&volume, &loaded, level, &NoProgress).unwrap();
            assert!(stored.is_full(), "level {level}: the stored full maps load");
        }
    }
}

#[test]
fn voxels_no_chain_reached_take_their_exact_nearest_landmark_in_both_scopes() {
    let volume = phantom();
    let dir = common::tempdir();
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    let loaded = hierarchy(&volume, &store);
    let levels = &loaded.hierarchy.levels;
    let level = levels.len();
    // A threshold no chain passes leaves many voxels without a strongest landmark.
    for threshold in [DEFAULT_THRESHOLD, 0.9] {
        let best = chain_levels(&volume, levels, level, threshold, &NoProgress)
            .pop()
            .unwrap();
        let empty: Vec<usize> = (0..best.len()).filter(|&v| best[v].is_none()).collect();
        if threshold > 0.5 {
            assert!(
                !empty.is_empty(),
                "threshold {threshold} leaves no voxel out"
            );
        }
        let original_voxel = &levels[level - 1].original_voxel;
        let positions =
            LevelMaps::positions_only(&volume, original_voxel, (best.clone(), 0.0), &NoProgress)
                .unwrap()
                .expect("few enough for brute force");
        let full = LevelMaps::from_chain(
            &volume,
            levels,
            Some(&loaded.hierarchy.knn),
            level,
            (best.clone(), 0.0),
            None,
            16,
            &NoProgress,
        )
        .unwrap();
        assert_eq!(positions.max_influence, full.max_influence);
        assert_eq!(positions.fallback_voxels, empty.len());
        let d = volume.channel_count();
        let mut q = vec![0.0f32; full.landmarks.stride()];
        for &v in &empty {
            full.landmarks
                .pad_into(&volume.attributes_slice()[v * d..(v + 1) * d], &mut q);
            assert_eq!(positions.max_influence[v], full.landmarks.nearest(&q).0);
        }
        for v in (0..best.len()).filter(|&v| best[v].is_some()) {
            assert_eq!(Some(positions.max_influence[v]), best[v]);
        }
    }
}

#[test]
fn maps_for_position_mode_refuse_the_searched_backends_and_the_cache() {
    let volume = phantom();
    let dir = common::tempdir();
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    let loaded = hierarchy(&volume, &store);
    let positions = load_or_build_position_maps(&volume, &loaded, 1, &NoProgress).unwrap();
    assert!(!positions.is_full());
    assert!(matches!(
        positions.cell(CellParams::default()),
        Err(MappingError::PositionsOnly)
    ));
    let refused = PreparedBackend::new(
        Backend::Cell(CellParams::default()),
        &positions.landmarks,
        Some(&positions),
        &volume,
        &NoProgress,
    );
    assert!(refused.is_err(), "the cell backend needs the full maps");
    // The exact backend needs only the landmark rows.
    let exact = PreparedBackend::new(
        Backend::Exact,
        &positions.landmarks,
        Some(&positions),
        &volume,
        &NoProgress,
    )
    .unwrap();
    assert!(exact.nearest().is_ok());
    let params = hsne_volume::mapping::cache::MapParams {
        level: 1,
        threshold: DEFAULT_THRESHOLD,
        graph_k: 16,
    };
    let path = dir.path().join("positions.hsne");
    assert!(hsne_volume::mapping::cache::save_maps(&positions, &params, 1, &path).is_err());
    assert!(!path.exists());
}

/// The files of `dir` whose names start with `prefix`.
fn files(dir: &std::path::Path, prefix: &str) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with(prefix)
        })
        .count()
}

#[test]
fn preprocess_stores_every_chain_unless_told_not_to_and_full_maps_when_asked() {
    let run = |dir: &std::path::Path, extra: &[&str]| {
        let cache = dir.to_str().unwrap();
        let mut args = vec![
            "preprocess",
            "phantom",
            "--dims",
            "12,10,8",
            "--channels",
            "5",
            "--levels",
            "2",
            "--no-embed",
            "--json",
            "--cache",
            cache,
        ];
        args.extend_from_slice(extra);
        common::json_stdout(&common::run(&args))
    };
    let plain = common::tempdir();
    let json = run(plain.path(), &[]);
    let levels = json["levels"].as_array().unwrap().len() - 1;
    assert_eq!(json["chain"]["levels"].as_u64(), Some(levels as u64));
    assert_eq!(json["chain"]["cached"].as_bool(), Some(false));
    assert_eq!(files(plain.path(), "chain-level"), levels);
    assert_eq!(files(plain.path(), "maps-level"), 0);
    let again = run(plain.path(), &[]);
    assert_eq!(again["chain"]["cached"].as_bool(), Some(true));

    let none = common::tempdir();
    let json = run(none.path(), &["--no-chain"]);
    assert!(json["chain"].is_null());
    assert_eq!(files(none.path(), "chain-level"), 0);

    let full = common::tempdir();
    let json = run(full.path(), &["--full-maps"]);
    assert_eq!(json["full_maps"].as_array().unwrap().len(), levels);
    assert_eq!(files(full.path(), "maps-level"), levels);
}
