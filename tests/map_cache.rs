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
    let mut p = HierarchyParams::default();
    p.hsne.scales = 2;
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
