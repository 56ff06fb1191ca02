//! Level maps by graph search (the path for levels too large for brute force) against the
//! brute-force maps: agreement, the sampled verification, determinism and the small extremes.

use hsne_volume::dr::{build_hierarchy, NoProgress, Progress};
use hsne_volume::mapping::{
    every_nth_voxel, CellLists, CellParams, LevelMaps, MapSearch, DEFAULT_SEARCH_CANDIDATES,
    EXACT_MAP_PAIRS, GRAPH_FROM_LANDMARKS,
};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Volume;
use std::sync::Mutex;

fn phantom(dims: [usize; 3], channels: usize) -> Volume {
    generate(&PhantomParams {
        dims,
        channels,
        seed: 5,
    })
    .unwrap()
}

/// The hierarchy of `volume` with the default parameters.
fn hierarchy_of(volume: &Volume) -> hsne_volume::dr::Hierarchy {
    build_hierarchy(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(volume.dims()),
        &Default::default(),
        &NoProgress,
    )
    .unwrap()
    .0
}

/// The searched maps' parameters with cell centres (which the product's default skips), so
/// that their agreement is checked too.
fn with_centres() -> hsne_volume::mapping::MapSearchParams {
    hsne_volume::mapping::MapSearchParams {
        cell_beam: hsne_volume::mapping::MAP_SEARCH_BEAM,
        ..Default::default()
    }
}

fn share_equal(a: &[u32], b: &[u32]) -> f64 {
    a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
}

#[test]
fn graph_searched_maps_agree_with_brute_force_and_say_how_well() {
    let volume = phantom([24, 20, 18], 26);
    let landmarks = every_nth_voxel(volume.voxel_count(), 9);
    let exact = LevelMaps::build_with(&volume, &landmarks, None, 12, MapSearch::Exact, &NoProgress)
        .unwrap();
    let graph =
        LevelMaps::build_searched(&volume, &landmarks, 12, with_centres(), &NoProgress).unwrap();
    assert_eq!(exact.search, MapSearch::Exact);
    assert!(exact.verification.is_none());
    // By default the searched maps skip the cell centres and say so; the rest is the same.
    let plain = LevelMaps::build_with(&volume, &landmarks, None, 12, MapSearch::Graph, &NoProgress)
        .unwrap();
    assert!(!plain.has_cell_centres() && exact.has_cell_centres());
    assert_eq!(plain.verification.unwrap().cell_agreement, None);
    assert_eq!(plain.nearest, graph.nearest);
    assert_eq!(plain.search_graph, graph.search_graph);
    let check = graph.verification.expect("graph maps carry a verification");
    let voxels = share_equal(&graph.nearest, &exact.nearest);
    let cells = share_equal(&graph.cell_nearest, &exact.cell_nearest);
    println!("voxels {voxels:.4} cells {cells:.4} sampled {check:?}");
    assert!(voxels > 0.97, "voxel agreement {voxels}");
    assert!(cells > 0.95, "cell-centre agreement {cells}");
    // The sampled check estimates the whole-volume agreement (2,000 of 8,640 voxels).
    assert!(check.sampled >= 1500 && check.sampled <= 2000, "{check:?}");
    assert!(
        (check.voxel_agreement - voxels).abs() < 0.03,
        "{check:?} vs {voxels}"
    );
    assert!(
        (check.cell_agreement.expect("asked for cell centres") - cells).abs() < 0.03,
        "{check:?} vs {cells}"
    );
    assert!(check.graph_recall > 0.9, "{check:?}");
    // A landmark's own voxel maps to it (distance 0).
    for (l, &v) in landmarks.iter().enumerate() {
        assert_eq!(graph.nearest[v as usize], l as u32);
    }
    // Graphs have the requested shape and stay in range.
    assert_eq!(graph.graph.k(), 12);
    assert_eq!(graph.search_graph.len(), landmarks.len());
    assert!(graph
        .search_graph
        .as_slice()
        .iter()
        .all(|&n| (n as usize) < landmarks.len()));
}

#[test]
fn graph_searched_maps_do_not_depend_on_threads() {
    let volume = phantom([16, 14, 12], 10);
    let landmarks = every_nth_voxel(volume.voxel_count(), 5);
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                LevelMaps::build_with(&volume, &landmarks, None, 8, MapSearch::Graph, &NoProgress)
                    .unwrap()
            })
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one.nearest, two.nearest);
    assert_eq!(one.cell_nearest, two.cell_nearest);
    assert_eq!(one.search_graph.as_slice(), two.search_graph.as_slice());
    assert_eq!(one.verification, two.verification);
}

#[test]
fn graph_search_of_a_hierarchy_level_uses_influence_and_handles_extremes() {
    let dims = [12, 12, 10];
    let volume = phantom(dims, 6);
    let h = hierarchy_of(&volume);
    let level = &h.levels[0];
    let influence = hsne_volume::dr::influence::influence_map(&h.levels, 1, 0.05);
    let exact = LevelMaps::build_with(
        &volume,
        &level.original_voxel,
        None,
        8,
        MapSearch::Exact,
        &NoProgress,
    )
    .unwrap();
    let graph = LevelMaps::build_with(
        &volume,
        &level.original_voxel,
        Some(influence),
        8,
        MapSearch::Graph,
        &NoProgress,
    )
    .unwrap();
    let agreement = share_equal(&graph.nearest, &exact.nearest);
    assert!(agreement > 0.97, "{agreement}");
    assert!(graph.influence.is_some());
    // One landmark: nothing to search, brute force is used whatever was asked.
    let one = LevelMaps::build_with(&volume, &[3], None, 8, MapSearch::Graph, &NoProgress).unwrap();
    assert_eq!(one.search, MapSearch::Exact);
    assert!(one.nearest.iter().all(|&n| n == 0));
    // Two landmarks, 1×N×M volume.
    let flat = phantom([1, 9, 7], 4);
    let two =
        LevelMaps::build_with(&flat, &[0, 40], None, 8, MapSearch::Graph, &NoProgress).unwrap();
    let two_exact =
        LevelMaps::build_with(&flat, &[0, 40], None, 8, MapSearch::Exact, &NoProgress).unwrap();
    assert_eq!(two.nearest, two_exact.nearest);
    assert_eq!(two.search, MapSearch::Graph);
    assert!(two.cell_nearest.is_empty() && two_exact.has_cell_centres());
    let with = LevelMaps::build_searched(&flat, &[0, 40], 8, with_centres(), &NoProgress).unwrap();
    assert_eq!(with.cell_nearest, two_exact.cell_nearest);
}

#[test]
fn auto_search_switches_at_the_pair_budget() {
    let at = (EXACT_MAP_PAIRS / 1_000_000.0) as usize;
    assert_eq!(MapSearch::auto(1_000_000, at), MapSearch::Exact);
    assert_eq!(MapSearch::auto(1_000_000, at + 1), MapSearch::Graph);
    // The thesis-size phantom's levels 1–3 (893,815 / 155,436 / 30,624 landmarks) search.
    assert_eq!(MapSearch::auto(5_941_250, 30_624), MapSearch::Graph);
    // Few landmarks in a huge volume: brute force is the cheaper.
    let few = GRAPH_FROM_LANDMARKS - 1;
    assert_eq!(MapSearch::auto(100_000_000, few), MapSearch::Exact);
    // Every level of the 64³ phantom stays exact.
    assert_eq!(MapSearch::auto(262_144, 42_281), MapSearch::Exact);
}

/// Records every stage with its announced total and the units reported for it.
#[derive(Default)]
struct Recorder {
    stages: Mutex<Vec<(String, u64, u64)>>,
}

impl Progress for Recorder {
    fn stage(&self, name: &str, total: u64) {
        self.stages
            .lock()
            .unwrap()
            .push((name.to_string(), total, 0));
    }

    fn advance(&self, units: u64) {
        if let Some(last) = self.stages.lock().unwrap().last_mut() {
            last.2 += units;
        }
    }
}

/// The stages of a build whose name contains `part`, as (total, units done).
fn stages_named(r: &Recorder, part: &str) -> Vec<(u64, u64)> {
    r.stages
        .lock()
        .unwrap()
        .iter()
        .filter(|(name, _, _)| name.contains(part))
        .map(|&(_, total, done)| (total, done))
        .collect()
}

#[test]
fn map_and_cell_list_builds_report_every_voxel_to_their_progress() {
    let volume = phantom([23, 11, 9], 6);
    let n = volume.voxel_count() as u64;
    let landmarks = every_nth_voxel(volume.voxel_count(), 7);
    let silent =
        LevelMaps::build_with(&volume, &landmarks, None, 8, MapSearch::Graph, &NoProgress).unwrap();
    for search in [MapSearch::Exact, MapSearch::Graph] {
        let r = Recorder::default();
        let maps = LevelMaps::build_with(&volume, &landmarks, None, 8, search, &r).unwrap();
        let per_voxel = stages_named(&r, "per voxel");
        let per_cell = stages_named(&r, "per cell");
        assert_eq!(per_voxel, vec![(n, n)], "{search:?}");
        // Searched maps build no cell centres by default.
        let cells = if search == MapSearch::Exact {
            vec![(n, n)]
        } else {
            vec![]
        };
        assert_eq!(per_cell, cells, "{search:?}");
        if search == MapSearch::Graph {
            // The landmark graph's descent reports its own stages, and each refining pass
            // covers every voxel again.
            assert!(!stages_named(&r, "kNN").is_empty());
            let passes = stages_named(&r, "refining");
            assert!(!passes.is_empty() && passes.iter().all(|&p| p == (n, n)));
            // Reporting changes nothing.
            assert_eq!(maps.nearest, silent.nearest);
            assert_eq!(maps.cell_nearest, silent.cell_nearest);
        }
    }
    let maps = silent;
    let r = Recorder::default();
    let search = maps.cell(CellParams::default()).unwrap();
    let lists = CellLists::build(
        volume.attributes_slice(),
        volume.channel_count(),
        hsne_volume::mapping::SampleGrid::of(&volume),
        &maps.nearest,
        &search,
        &r,
    )
    .unwrap();
    assert_eq!(stages_named(&r, "candidate lists"), vec![(n, n)]);
    let quiet = CellLists::build(
        volume.attributes_slice(),
        volume.channel_count(),
        hsne_volume::mapping::SampleGrid::of(&volume),
        &maps.nearest,
        &search,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(lists.mean_len(), quiet.mean_len());
}

/// The landmark graph gathered from a real level's transition matrix: the searched maps agree
/// with brute force as well as the NN-descent graph's, in every level, on any thread count.
#[test]
fn maps_searched_on_the_transition_graph_agree_with_brute_force_on_any_thread_count() {
    use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
    use hsne_volume::mapping::GraphSource;
    let dims = [22, 20, 18];
    let volume = phantom(dims, 26);
    let h = hierarchy_of(&volume);
    assert!(h.levels.len() >= 2, "{} levels", h.levels.len());
    for level in 1..=h.levels.len() {
        let lv = &h.levels[level - 1];
        if lv.len() < 2 {
            continue;
        }
        let exact = LevelMaps::build_with(
            &volume,
            &lv.original_voxel,
            None,
            8,
            MapSearch::Exact,
            &NoProgress,
        )
        .unwrap();
        let best = max_influence_landmarks(&h.levels, level, DEFAULT_THRESHOLD);
        let on = |threads: usize, source: GraphSource| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    LevelMaps::build_searched_from(
                        &volume,
                        &h.levels,
                        None,
                        level,
                        Some(best.clone()),
                        8,
                        with_centres(),
                        source,
                        &NoProgress,
                    )
                    .unwrap()
                })
        };
        let (one, two) = (
            on(1, GraphSource::Transition),
            on(2, GraphSource::Transition),
        );
        assert_eq!(one.nearest, two.nearest, "level {level}");
        assert_eq!(one.cell_nearest, two.cell_nearest, "level {level}");
        assert_eq!(one.graph.as_slice(), two.graph.as_slice(), "level {level}");
        assert_eq!(
            one.search_graph.as_slice(),
            two.search_graph.as_slice(),
            "level {level}"
        );
        let descent = on(2, GraphSource::Descent);
        let voxels = share_equal(&one.nearest, &exact.nearest);
        let cells = share_equal(&one.cell_nearest, &exact.cell_nearest);
        let (dv, dc) = (
            share_equal(&descent.nearest, &exact.nearest),
            share_equal(&descent.cell_nearest, &exact.cell_nearest),
        );
        let recall = one.verification.unwrap().graph_recall;
        println!(
            "level {level} ({} landmarks): transition graph recall {recall:.3}, voxels \
             {voxels:.4} cells {cells:.4}; descent voxels {dv:.4} cells {dc:.4}",
            lv.len()
        );
        assert!(
            voxels >= 0.98 && voxels >= dv - 0.01,
            "level {level}: {voxels} vs {dv}"
        );
        assert!(
            cells >= 0.95 && cells >= dc - 0.02,
            "level {level}: {cells} vs {dc}"
        );
        // Each landmark's candidate list holds 128 others, or every other one on a level of
        // at most 129 landmarks. The transition rows and two hops of them reach most, not
        // all, of a level that small: level 3 here had 33 landmarks and recall 0.830 with
        // the pull rounds' kNN graph, and 44 landmarks and recall 0.706 with the local join's
        // (its voxels agree with brute force either way, asserted above).
        let bar = if lv.len() <= DEFAULT_SEARCH_CANDIDATES + 1 {
            0.6
        } else {
            0.8
        };
        assert!(recall > bar, "level {level}: recall {recall} (bar {bar})");
    }
}

/// Maps of a real hierarchy's level 1 from the voxels' own kNN lists (the graph the
/// hierarchy was built on): they agree with brute force at least as well as the NN-descent
/// graph's, are the same on 1 and 2 threads, on a plain and on a masked volume; a level whose
/// lists hold too few landmarks, and lists that fail the sampled check, give exactly the
/// NN-descent maps.
#[test]
fn maps_from_the_voxels_knn_lists_agree_with_brute_force_on_any_thread_count() {
    use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
    use hsne_volume::mapping::{lists_pay, two_hops_pay, GraphSource};
    let plain = phantom([22, 20, 18], 26);
    // Half the grid outside: the lists are over the foreground's rows.
    let inside: Vec<bool> = (0..plain.grid_voxel_count()).map(|v| v % 22 < 14).collect();
    let masked = plain.clone().with_mask(&inside).unwrap();
    for volume in [plain, masked] {
        let h = hierarchy_of(&volume);
        let rows = volume.voxel_count();
        assert!(lists_pay(&h.knn, rows, h.levels[0].len()), "level 1");
        let coarse = h.levels.len();
        assert!(
            !lists_pay(&h.knn, rows, h.levels[coarse - 1].len()),
            "level {coarse}: {} landmarks",
            h.levels[coarse - 1].len()
        );
        for level in [1, coarse] {
            let lv = &h.levels[level - 1];
            let exact = LevelMaps::build_with(
                &volume,
                &lv.original_voxel,
                None,
                8,
                MapSearch::Exact,
                &NoProgress,
            )
            .unwrap();
            let best = max_influence_landmarks(&h.levels, level, DEFAULT_THRESHOLD);
            let on_with = |threads: usize, source: GraphSource, progress: &dyn Progress| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| {
                        LevelMaps::build_searched_from(
                            &volume,
                            &h.levels,
                            Some(&h.knn),
                            level,
                            Some(best.clone()),
                            8,
                            with_centres(),
                            source,
                            progress,
                        )
                        .unwrap()
                    })
            };
            let on = |threads: usize, source: GraphSource| on_with(threads, source, &NoProgress);
            let (one, two) = (
                on(1, GraphSource::VoxelLists),
                on(2, GraphSource::VoxelLists),
            );
            let descent = on(2, GraphSource::Descent);
            let same = |a: &LevelMaps, b: &LevelMaps| {
                assert_eq!(a.nearest, b.nearest, "level {level}");
                assert_eq!(a.cell_nearest, b.cell_nearest, "level {level}");
                assert_eq!(a.graph.as_slice(), b.graph.as_slice(), "level {level}");
                assert_eq!(a.search_graph.as_slice(), b.search_graph.as_slice());
            };
            same(&one, &two);
            if level == coarse {
                // Too few listed landmarks for the lists' graphs: the graphs are NN-descent's,
                // but the lists two hops deep answer the voxels.
                assert!(two_hops_pay(&h.knn, rows, lv.len()), "level {coarse}");
                assert_eq!(one.graph.as_slice(), descent.graph.as_slice());
                assert_eq!(one.search_graph.as_slice(), descent.search_graph.as_slice());
                let r = Recorder::default();
                on_with(2, GraphSource::VoxelLists, &r);
                let all = [(rows as u64, rows as u64)];
                assert_eq!(stages_named(&r, "kNN lists, two hops deep"), all);
                // The descent always follows the answers two hops deep, and its answers face
                // the sampled check.
                assert_eq!(stages_named(&r, "descent from the answers"), all);
                assert_eq!(
                    stages_named(&r, "two hops deep against brute force").len(),
                    1
                );
            } else {
                // Lists that are not the voxels' neighbours (each row's next rows) fail the
                // sampled check against brute force and are not used either.
                let mut wrong = h.knn.clone();
                for (i, u) in wrong.neighbours.iter_mut().enumerate() {
                    *u = ((i / wrong.k + 1 + i % wrong.k) % wrong.n) as u32;
                }
                let unused = rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    .build()
                    .unwrap()
                    .install(|| {
                        LevelMaps::build_searched_from(
                            &volume,
                            &h.levels,
                            Some(&wrong),
                            level,
                            Some(best.clone()),
                            8,
                            with_centres(),
                            GraphSource::VoxelLists,
                            &NoProgress,
                        )
                        .unwrap()
                    });
                same(&unused, &descent);
            }
            let voxels = share_equal(&one.nearest, &exact.nearest);
            let cells = share_equal(&one.cell_nearest, &exact.cell_nearest);
            let (dv, dc) = (
                share_equal(&descent.nearest, &exact.nearest),
                share_equal(&descent.cell_nearest, &exact.cell_nearest),
            );
            println!(
                "{rows} rows, level {level} ({} landmarks): lists voxels {voxels:.4} cells \
                 {cells:.4}; descent voxels {dv:.4} cells {dc:.4}",
                lv.len()
            );
            assert!(voxels >= 0.99 && voxels >= dv - 0.002, "{voxels} vs {dv}");
            assert!(cells >= 0.95 && cells >= dc - 0.02, "{cells} vs {dc}");
        }
    }
}

/// Keeps the notes a build leaves for the person.
#[derive(Default)]
struct Notes(Mutex<Vec<String>>);

impl Progress for Notes {
    fn stage(&self, _name: &str, _total: u64) {}
    fn note(&self, text: &str) {
        self.0.lock().unwrap().push(text.to_string());
    }
}

#[test]
fn a_lists_graph_that_recalls_too_little_is_replaced_by_nn_descent() {
    use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
    use hsne_volume::mapping::{lists_pay, GraphSource};
    // Smooth, nearly one-dimensional attributes (the grid position, squeezed across x, as in
    // a smooth scan): a voxel's list spans so small a neighbourhood that the lists' answers
    // are right while their landmark graph misses the landmarks' other neighbours (MNI152,
    // 3 channels: 0.397).
    let dims = [24, 22, 20];
    const JITTER: f32 = 0.04;
    let values: Vec<f32> = (0..dims.iter().product::<usize>())
        .flat_map(|v| {
            let (x, y, z) = (v % 24, v / 24 % 22, v / (24 * 22));
            // A fixed jitter of about a voxel's spacing, as a scan's noise.
            let j = |c: usize| ((v * 7919 + c * 104_729) % 1009) as f32 / 1009.0 * JITTER;
            [
                x as f32 / 24.0 + j(0),
                0.1 * y as f32 / 22.0 + j(1),
                0.1 * z as f32 / 20.0 + j(2),
            ]
        })
        .collect();
    let volume = Volume::new(
        dims,
        [1.0; 3],
        hsne_volume::volume::SpacingUnit::Unitless,
        vec!["x".into(), "y".into(), "z".into()],
        ndarray::Array2::from_shape_vec((values.len() / 3, 3), values).unwrap(),
        None,
    )
    .unwrap();
    let h = hierarchy_of(&volume);
    let (n, l) = (volume.voxel_count(), h.levels[0].len());
    assert!(
        lists_pay(&h.knn, n, l),
        "{n} voxels, {l} landmarks, k {}",
        h.knn.k
    );
    let best = max_influence_landmarks(&h.levels, 1, DEFAULT_THRESHOLD);
    let build = |source: GraphSource, notes: &Notes| {
        LevelMaps::build_searched_from(
            &volume,
            &h.levels,
            Some(&h.knn),
            1,
            Some(best.clone()),
            8,
            with_centres(),
            source,
            notes,
        )
        .unwrap()
    };
    let notes = Notes::default();
    let lists = build(GraphSource::VoxelLists, &notes);
    let descent = build(GraphSource::Descent, &Notes::default());
    let notes = notes.0.into_inner().unwrap();
    let replaced: Vec<&String> = notes
        .iter()
        .filter(|n| n.contains("NN-descent instead"))
        .collect();
    assert_eq!(replaced.len(), 1, "notes: {notes:?}");
    println!("{}", replaced[0]);
    // The graphs are NN-descent's, bit for bit; the voxels' answers still come from the lists.
    assert_eq!(lists.graph.as_slice(), descent.graph.as_slice());
    assert_eq!(
        lists.search_graph.as_slice(),
        descent.search_graph.as_slice()
    );
    assert!(
        !notes.iter().any(|n| n.contains("searching instead")),
        "the lists' answers passed their check: {notes:?}"
    );
    let exact = LevelMaps::build_with(
        &volume,
        &h.levels[0].original_voxel,
        None,
        8,
        MapSearch::Exact,
        &NoProgress,
    )
    .unwrap();
    let voxels = share_equal(&lists.nearest, &exact.nearest);
    let cells = share_equal(&lists.cell_nearest, &exact.cell_nearest);
    println!("voxels {voxels:.4}, cell centres {cells:.4}");
    assert!(voxels >= 0.99 && cells >= 0.95, "{voxels} {cells}");
}

#[test]
fn every_level_chained_in_one_pass_brick_by_brick_is_each_level_chained_alone() {
    use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
    use hsne_volume::mapping::chain_levels;
    let plain = phantom([19, 17, 15], 8);
    let inside: Vec<bool> = (0..plain.grid_voxel_count()).map(|v| v % 7 != 3).collect();
    let masked = plain.clone().with_mask(&inside).unwrap();
    for volume in [plain, masked] {
        let h = hierarchy_of(&volume);
        let top = h.levels.len();
        assert!(top >= 3, "{top} levels");
        let alone: Vec<Vec<Option<u32>>> = (1..=top)
            .map(|s| max_influence_landmarks(&h.levels, s, DEFAULT_THRESHOLD))
            .collect();
        // A high threshold passes fewer landmarks on and retries more often: one pass gives
        // each level's own chain there too.
        for threshold in [DEFAULT_THRESHOLD, 0.5] {
            for threads in [1, 2] {
                let all = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| chain_levels(&volume, &h.levels, top, threshold, &NoProgress));
                assert_eq!(all.len(), top);
                for (s, chained) in all.iter().enumerate() {
                    let expected = if threshold == DEFAULT_THRESHOLD {
                        alone[s].clone()
                    } else {
                        max_influence_landmarks(&h.levels, s + 1, threshold)
                    };
                    assert_eq!(chained, &expected, "level {}, {threads} threads", s + 1);
                }
            }
        }
    }
}
