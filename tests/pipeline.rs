//! The pipeline layer: the one backend factory (validation, and every choice answering as the
//! backend it stands for) and the store's load-or-build round trip.

use hsne_volume::dr::{HierarchyParams, NoProgress};
use hsne_volume::mapping::{
    every_nth_voxel, CellParams, HnswParams, LevelMaps, MapSearch, NearestLandmark, MAX_BEAM,
};
use hsne_volume::pipeline::backend::parse_beam;
use hsne_volume::pipeline::{load_or_build, Backend, PipelineError, PreparedBackend, Store};
use hsne_volume::volume::phantom::{generate, PhantomParams};

mod common;

#[test]
fn backend_choices_out_of_range_are_refused_with_a_reason() {
    for bad in [
        Backend::Cell(CellParams {
            beam: 0,
            ..CellParams::default()
        }),
        Backend::Cell(CellParams {
            beam: MAX_BEAM + 1,
            ..CellParams::default()
        }),
        Backend::CellListDescent { beam: 0 },
        Backend::Hnsw(HnswParams {
            ef: 0,
            ..HnswParams::default()
        }),
    ] {
        let e = bad.validate().expect_err("out of range");
        assert!(matches!(e, PipelineError::Backend(_)), "{e}");
        assert!(!e.to_string().is_empty());
    }
    assert_eq!(parse_beam("8"), Ok(8));
    assert!(parse_beam("0").is_err() && parse_beam("65").is_err() && parse_beam("x").is_err());
}

#[test]
fn every_backend_from_the_factory_answers_like_its_own_construction() {
    let volume = generate(&PhantomParams {
        dims: [14, 12, 10],
        channels: 6,
        seed: 3,
    })
    .unwrap();
    let landmarks = every_nth_voxel(volume.voxel_count(), 7);
    let maps =
        LevelMaps::build_with(&volume, &landmarks, None, 8, MapSearch::Exact, &NoProgress).unwrap();
    let cell = CellParams::default();
    let direct_cell = maps.cell(cell).unwrap();
    let exact = maps.exact();
    let grid = hsne_volume::mapping::VoxelGrid::new(volume.dims());
    let stride = maps.landmarks.stride();
    for choice in [
        Backend::Exact,
        Backend::Cell(cell),
        Backend::Hnsw(HnswParams::default()),
        Backend::CellList,
        Backend::CellListDescent { beam: 4 },
    ] {
        let prepared =
            PreparedBackend::new(choice, &maps.landmarks, Some(&maps), &volume, &NoProgress)
                .unwrap();
        assert_eq!(prepared.choice(), choice);
        assert_eq!(
            prepared.cell_lists().is_some(),
            matches!(choice, Backend::CellList | Backend::CellListDescent { .. })
        );
        let nn = prepared.nearest().unwrap();
        assert_eq!(nn.landmark_count(), landmarks.len());
        let (mut agree, mut total) = (0usize, 0usize);
        let mut sample = vec![0f32; stride];
        for z in 0..9 {
            let p = [z as f32 * 1.3 + 0.2, z as f32 * 1.1 + 0.4, z as f32 + 0.3];
            let ctx = grid.context(p);
            hsne_volume::mapping::interpolate(
                volume.attributes_slice(),
                volume.channel_count(),
                &ctx,
                &mut sample,
            );
            let answer = nn.nearest(&sample, &ctx);
            let truth = exact.nearest(&sample, &ctx);
            if choice == Backend::Cell(cell) {
                // The factory's cell backend is the maps' own, answer for answer.
                assert_eq!(answer, direct_cell.nearest(&sample, &ctx));
            }
            if choice == Backend::Exact {
                assert_eq!(answer, truth);
            }
            agree += usize::from(answer == truth);
            total += 1;
        }
        assert!(agree * 2 >= total, "{}: {agree} of {total}", choice.label());
    }
    // Only HNSW serves a level without maps (the flat baseline).
    let e = PreparedBackend::new(Backend::Exact, &maps.landmarks, None, &volume, &NoProgress)
        .err()
        .expect("exact needs maps");
    assert!(e.to_string().contains("needs the level's maps"), "{e}");
}

#[test]
fn the_store_builds_once_then_loads_the_same_hierarchy() {
    let dir = common::tempdir();
    let volume = generate(&PhantomParams {
        dims: [12, 10, 8],
        channels: 5,
        seed: 11,
    })
    .unwrap();
    let mut params = HierarchyParams::default();
    params.knn.k = 10;
    params.hsne.scales = 3;
    let store = Store::new(Some(dir.path().to_path_buf()), false);
    let built = load_or_build(&volume, &params, &store, &NoProgress).unwrap();
    assert!(built.built.is_some());
    let loaded = load_or_build(&volume, &params, &store, &NoProgress).unwrap();
    assert!(loaded.built.is_none(), "the second call loads");
    assert_eq!(loaded.key, built.key);
    assert_eq!(loaded.path, built.path);
    assert_eq!(loaded.hierarchy.levels.len(), built.hierarchy.levels.len());
    for (a, b) in loaded.hierarchy.levels.iter().zip(&built.hierarchy.levels) {
        assert_eq!(a.original_voxel, b.original_voxel);
        assert_eq!(a.weights, b.weights);
    }
    let rebuilt = load_or_build(
        &volume,
        &params,
        &Store::new(Some(dir.path().to_path_buf()), true),
        &NoProgress,
    )
    .unwrap();
    assert!(rebuilt.built.is_some(), "--rebuild builds again");
    assert!(matches!(
        loaded.check_landmark_level(0),
        Err(PipelineError::NoSuchLevel { level: 0, .. })
    ));
}
