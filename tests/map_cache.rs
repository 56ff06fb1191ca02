//! Level maps cached on disk: a revisited level loads what was built, bit for bit; a damaged
//! or stale file is noted and rebuilt; masked volumes round-trip too.

mod common;

use hsne_volume::dr::{HierarchyParams, NoProgress, Progress};
use hsne_volume::mapping::cache::{load_maps, maps_key, maps_path_for, save_maps, MapParams};
use hsne_volume::mapping::LevelMaps;
use hsne_volume::pipeline::hierarchy::load_or_build;
use hsne_volume::pipeline::store::Store;
use hsne_volume::pipeline::{load_or_build_maps, Loaded};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{AutoMask, Volume};
use std::sync::Mutex;

/// Records stages and notes.
#[derive(Default)]
struct Recorder {
    stages: Mutex<Vec<String>>,
    notes: Mutex<Vec<String>>,
}

impl Progress for Recorder {
    fn stage(&self, name: &str, _total: u64) {
        self.stages.lock().unwrap().push(name.to_string());
    }
    fn advance(&self, _units: u64) {}
    fn note(&self, text: &str) {
        self.notes.lock().unwrap().push(text.to_string());
    }
}

fn hierarchy(volume: &Volume, store: &Store) -> Loaded {
    hierarchy_of(volume, store, 2)
}

fn hierarchy_of(volume: &Volume, store: &Store, scales: usize) -> Loaded {
    let mut p = HierarchyParams::default();
    p.hsne.scales = scales;
    load_or_build(volume, &p, store, &NoProgress).unwrap()
}

fn assert_same(a: &LevelMaps, b: &LevelMaps) {
    assert_eq!(a.nearest, b.nearest);
    assert_eq!(a.cell_nearest, b.cell_nearest);
    assert_eq!(a.max_influence, b.max_influence);
    assert_eq!(a.graph.as_slice(), b.graph.as_slice());
    assert_eq!(a.search_graph.as_slice(), b.search_graph.as_slice());
    assert_eq!(a.fallback_voxels, b.fallback_voxels);
    assert_eq!(a.landmarks.original_voxel(), b.landmarks.original_voxel());
}

fn phantom() -> Volume {
    generate(&PhantomParams {
        dims: [12, 12, 12],
        channels: 6,
        seed: 5,
    })
    .unwrap()
}

#[test]
fn a_revisited_level_loads_the_maps_it_built() {
    let dir = common::tempdir();
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    for volume in [phantom(), {
        let v = common::padded_phantom();
        let inside = AutoMask::Minimum.inside(v.attributes_slice(), v.channel_count());
        v.with_mask(&inside).unwrap()
    }] {
        let loaded = hierarchy(&volume, &store);
        let first = Recorder::default();
        let built = load_or_build_maps(&volume, &loaded, 1, &first).unwrap();
        assert!(
            !first.stages.lock().unwrap().is_empty(),
            "the first visit builds"
        );
        let again = Recorder::default();
        let cached = load_or_build_maps(&volume, &loaded, 1, &again).unwrap();
        assert!(
            again.stages.lock().unwrap().is_empty(),
            "a revisit builds nothing"
        );
        assert!(again.notes.lock().unwrap().is_empty());
        assert_same(&built, &cached);
        // A rebuilding store builds again, to the same maps.
        let rebuild = Store::new(Some(dir.path().to_path_buf()), true);
        let loaded_again = Loaded {
            store: rebuild,
            ..hierarchy(&volume, &store)
        };
        let r = Recorder::default();
        assert_same(
            &built,
            &load_or_build_maps(&volume, &loaded_again, 1, &r).unwrap(),
        );
        assert!(!r.stages.lock().unwrap().is_empty());
    }
}

#[test]
fn damaged_and_stale_map_files_are_rebuilt() {
    let dir = common::tempdir();
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    let volume = phantom();
    let loaded = hierarchy(&volume, &store);
    let built = load_or_build_maps(&volume, &loaded, 1, &NoProgress).unwrap();
    let params = MapParams {
        level: 1,
        threshold: hsne_volume::dr::influence::DEFAULT_THRESHOLD,
        graph_k: hsne_volume::mapping::DEFAULT_GRAPH_K,
    };
    let key = maps_key(loaded.key, &params);
    let path = maps_path_for(dir.path(), 1, key);
    assert!(path.exists());
    let original = loaded.hierarchy.levels[0].original_voxel.clone();

    // One flipped byte in the payload: refused as corrupt, noted, rebuilt and rewritten.
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let e = load_maps(&volume, &original, &params, key, &path).unwrap_err();
    assert!(e.to_string().contains("corrupt"), "{e}");
    let r = Recorder::default();
    assert_same(
        &built,
        &load_or_build_maps(&volume, &loaded, 1, &r).unwrap(),
    );
    let notes = r.notes.lock().unwrap().join("\n");
    assert!(
        notes.contains("corrupt") && notes.contains("rebuilding"),
        "{notes}"
    );
    assert_same(
        &built,
        &load_maps(&volume, &original, &params, key, &path).unwrap(),
    );

    // Truncated: corrupt as well.
    std::fs::write(&path, &bytes[..bytes.len() - 9]).unwrap();
    assert!(load_maps(&volume, &original, &params, key, &path).is_err());

    // Another key (other data, mask or parameters) at that path: stale.
    save_maps(&built, &params, key, &path).unwrap();
    let e = load_maps(&volume, &original, &params, key ^ 1, &path).unwrap_err();
    assert!(e.to_string().contains("stale"), "{e}");
    // Other parameters stored under the asked-for key: stale too.
    let other = MapParams {
        graph_k: params.graph_k + 1,
        ..params
    };
    save_maps(&built, &other, key, &path).unwrap();
    let e = load_maps(&volume, &original, &params, key, &path).unwrap_err();
    assert!(e.to_string().contains("stale"), "{e}");
    // Maps of another volume's size under the right key: refused by the consistency check.
    save_maps(&built, &params, key, &path).unwrap();
    let bigger = generate(&PhantomParams {
        dims: [13, 12, 12],
        channels: 6,
        seed: 5,
    })
    .unwrap();
    let e = load_maps(&bigger, &original, &params, key, &path).unwrap_err();
    assert!(e.to_string().contains("corrupt"), "{e}");
    // Each level and key has its own file.
    assert_ne!(
        maps_key(loaded.key, &params),
        maps_key(loaded.key, &MapParams { level: 2, ..params })
    );
}

#[test]
fn a_coarse_level_leaves_the_chains_of_the_finer_levels_and_they_are_checked() {
    use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
    use hsne_volume::mapping::cache::{chain_key, chain_path_for, load_chain, save_chain};
    let dir = common::tempdir();
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    let volume = phantom();
    let loaded = hierarchy_of(&volume, &store, 3);
    let levels = &loaded.hierarchy.levels;
    assert_eq!(levels.len(), 2);
    let t = DEFAULT_THRESHOLD;
    let path = |s: usize| chain_path_for(dir.path(), s, chain_key(loaded.key, s, t));
    // Level 2's maps chain every voxel through level 1 and keep both levels' chains.
    let coarse = load_or_build_maps(&volume, &loaded, 2, &NoProgress).unwrap();
    for s in [1, 2] {
        let stored = load_chain(
            &volume,
            levels[s - 1].len(),
            (s, t),
            chain_key(loaded.key, s, t),
            &path(s),
        )
        .unwrap();
        assert_eq!(stored, max_influence_landmarks(levels, s, t), "level {s}");
    }
    // Level 1's maps then chain nothing, and are the maps level 1 builds from scratch.
    let r = Recorder::default();
    let fine = load_or_build_maps(&volume, &loaded, 1, &r).unwrap();
    let stages = r.stages.lock().unwrap().join("\n");
    assert!(!stages.contains("chaining"), "{stages}");
    let fresh_dir = common::tempdir();
    let fresh = Loaded {
        store: Store::new(Some(fresh_dir.path().to_path_buf()), false),
        ..hierarchy_of(&volume, &store, 3)
    };
    assert_same(
        &fine,
        &load_or_build_maps(&volume, &fresh, 1, &NoProgress).unwrap(),
    );
    assert_ne!(coarse.max_influence.len(), 0);

    // A damaged chain file: refused, noted, chained again and rewritten.
    let maps1 = maps_path_for(
        dir.path(),
        1,
        maps_key(
            loaded.key,
            &MapParams {
                level: 1,
                threshold: t,
                graph_k: hsne_volume::mapping::DEFAULT_GRAPH_K,
            },
        ),
    );
    std::fs::remove_file(&maps1).unwrap();
    let mut bytes = std::fs::read(path(1)).unwrap();
    let at = bytes.len() - 12;
    bytes[at] ^= 0x01;
    std::fs::write(path(1), &bytes).unwrap();
    let r = Recorder::default();
    assert_same(&fine, &load_or_build_maps(&volume, &loaded, 1, &r).unwrap());
    let notes = r.notes.lock().unwrap().join("\n");
    assert!(
        notes.contains("corrupt") && notes.contains("rebuilding"),
        "{notes}"
    );
    assert!(r.stages.lock().unwrap().join("\n").contains("chaining"));
    let key1 = chain_key(loaded.key, 1, t);
    let l1 = levels[0].len();
    assert!(load_chain(&volume, l1, (1, t), key1, &path(1)).is_ok());

    // Stale: another key, another level or threshold stored under this key.
    let best = max_influence_landmarks(levels, 1, t);
    assert!(load_chain(&volume, l1, (1, t), key1 ^ 1, &path(1))
        .unwrap_err()
        .to_string()
        .contains("stale"));
    save_chain(&best, 1, t * 2.0, key1, &path(1)).unwrap();
    assert!(load_chain(&volume, l1, (1, t), key1, &path(1))
        .unwrap_err()
        .to_string()
        .contains("stale"));
    // Inconsistent: too few rows, or landmarks the level does not have.
    save_chain(&best[1..], 1, t, key1, &path(1)).unwrap();
    let e = load_chain(&volume, l1, (1, t), key1, &path(1)).unwrap_err();
    assert!(e.to_string().contains("corrupt"), "{e}");
    save_chain(&best, 1, t, key1, &path(1)).unwrap();
    let e = load_chain(&volume, l1 - 1, (1, t), key1, &path(1)).unwrap_err();
    assert!(e.to_string().contains("corrupt"), "{e}");
    // Truncated.
    let bytes = std::fs::read(path(1)).unwrap();
    std::fs::write(path(1), &bytes[..bytes.len() - 5]).unwrap();
    assert!(load_chain(&volume, l1, (1, t), key1, &path(1)).is_err());
    assert_ne!(chain_key(loaded.key, 1, t), chain_key(loaded.key, 2, t));
}

/// Searched maps without cell centres (the default past brute force's reach) round-trip as
/// such, and the `cell` backend searches on them without the centre seed.
#[test]
fn maps_without_cell_centres_round_trip_and_serve_the_cell_backend() {
    use hsne_volume::mapping::{every_nth_voxel, CellParams, MapSearch, NearestLandmark};
    let volume = phantom();
    let original = every_nth_voxel(volume.voxel_count(), 5);
    let built =
        LevelMaps::build_with(&volume, &original, None, 8, MapSearch::Graph, &NoProgress).unwrap();
    assert!(!built.has_cell_centres());
    let dir = common::tempdir();
    let path = dir.path().join("maps.hsne");
    let params = MapParams {
        level: 1,
        threshold: 0.5,
        graph_k: 8,
    };
    save_maps(&built, &params, 7, &path).unwrap();
    let loaded = load_maps(&volume, &original, &params, 7, &path).unwrap();
    assert_same(&built, &loaded);
    assert!(!loaded.has_cell_centres());
    let check = loaded
        .verification
        .expect("searched maps carry their check");
    assert_eq!(check.cell_agreement, None);
    assert_eq!(check.sampled, built.verification.unwrap().sampled);
    let cell = loaded.cell(CellParams::default()).unwrap();
    assert_eq!(cell.cell_count(), None);
    // At a voxel centre the sample is the voxel, whose listed answer the search starts from.
    let grid = hsne_volume::mapping::SampleGrid::of(&volume);
    let ctx = grid.context([3.0, 4.0, 5.0]).unwrap();
    let mut q = vec![0.0f32; loaded.landmarks.stride()];
    hsne_volume::mapping::interpolate(volume.attributes_slice(), 6, &ctx, &mut q);
    let v = 3 + 12 * (4 + 12 * 5);
    assert_eq!(cell.nearest(&q, &ctx), loaded.landmarks.nearest(&q).0);
    assert_eq!(loaded.nearest[v], loaded.landmarks.nearest(&q).0);
}
