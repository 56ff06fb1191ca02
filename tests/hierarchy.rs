//! The HSNE hierarchy: reproducibility, weights, extremes, cache.

mod common;

use hsne_volume::dr::cache;
use hsne_volume::dr::hsne::StopReason;
use hsne_volume::dr::influence::{influence_map, visit_chained_rows, DEFAULT_THRESHOLD};
use hsne_volume::dr::{build_hierarchy, Hierarchy, HierarchyParams, NoProgress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{Normalisation, Volume};

fn phantom(dims: [usize; 3], channels: usize) -> Volume {
    let mut v = generate(&PhantomParams {
        dims,
        channels,
        seed: 3,
    })
    .unwrap();
    v.normalise(Normalisation::MinMax);
    v
}

fn small_params(seed: u64) -> HierarchyParams {
    let mut p = HierarchyParams::default();
    p.knn.k = 30;
    p.knn.exact_up_to = 0; // exercise HNSW even on small inputs
    p.knn.recall_sample = 100;
    p.hsne.seed = seed;
    p
}

fn build(data: &[f32], d: usize, p: &HierarchyParams) -> Hierarchy {
    build_hierarchy(data, d, None, p, &NoProgress).unwrap().0
}

fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn same_seed_is_bit_identical_on_one_and_two_threads_and_seeds_differ() {
    let v = phantom([18, 16, 14], 8);
    let p = small_params(11);
    let one = on_threads(1, || build(v.attributes_slice(), 8, &p));
    let two = on_threads(2, || build(v.attributes_slice(), 8, &p));
    assert_eq!(one, two);
    assert_eq!(one.levels.len(), 3, "{:?}", one.stopped);
    // Identical files, byte for byte.
    let dir = common::tempdir();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    cache::save(&one, 7, &a).unwrap();
    cache::save(&two, 7, &b).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Another seed picks other landmarks.
    let other = build(v.attributes_slice(), 8, &small_params(12));
    assert_ne!(other.levels[0].original_voxel, one.levels[0].original_voxel);
}

#[test]
fn levels_shrink_weights_add_up_and_classes_stay_apart() {
    let v = phantom([20, 20, 20], 10);
    let h = build(v.attributes_slice(), 10, &small_params(1));
    let mut previous_total = h.voxels as f64;
    for (i, level) in h.levels.iter().enumerate() {
        let ratio = level.len() as f64 / h.points(i) as f64;
        assert!(ratio > 0.02 && ratio < 0.6, "level {} ratio {ratio}", i + 1);
        let total: f64 = level.weights.iter().map(|&w| w as f64).sum();
        let expected = previous_total * (1.0 - level.unreached_share);
        assert!(
            (total - expected).abs() <= 1e-3 * expected,
            "level {}: weights {total} vs {expected}",
            i + 1
        );
        assert!(
            level.unreached_share < 0.1,
            "level {} unreached {}",
            i + 1,
            level.unreached_share
        );
        // Transition rows are stochastic.
        for r in 0..level.transition.nrows() {
            let s = level.transition.row_sum(r);
            assert!(s == 0.0 || (s - 1.0).abs() < 1e-4, "row {r} sums to {s}");
        }
        // Landmarks keep their original voxel by composition.
        let prev = &level.previous_index;
        for (l, &ov) in level.original_voxel.iter().enumerate() {
            let expect = if i == 0 {
                prev[l]
            } else {
                h.levels[i - 1].original_voxel[prev[l] as usize]
            };
            assert_eq!(ov, expect);
        }
        previous_total = total;
    }
    // Influence rows are normalised and the max-influence landmark's own label usually
    // matches the voxel's.
    let labels = v.labels().unwrap();
    let map = influence_map(&h.levels, 2, DEFAULT_THRESHOLD);
    let best = map.max_influence();
    let mut agree = 0;
    for (vox, b) in best.iter().enumerate() {
        let s = map.rows.row_sum(vox);
        assert!(s == 0.0 || (s - 1.0).abs() < 1e-4);
        if let Some(l) = b {
            let lv = h.levels[1].original_voxel[*l as usize];
            agree += (labels[lv as usize] == labels[vox]) as usize;
        }
    }
    assert!(
        agree as f64 / h.voxels as f64 > 0.8,
        "label agreement {agree}"
    );
    // The summaries' block-wise visit gives exactly the map's rows, in voxel order.
    let mut next = 0;
    visit_chained_rows(&h.levels, 2, DEFAULT_THRESHOLD, |vox, row| {
        assert_eq!(vox, next);
        next += 1;
        let (ls, ws) = map.rows.row(vox);
        let want: Vec<(u32, f32)> = ls.iter().copied().zip(ws.iter().copied()).collect();
        assert_eq!(row, want, "voxel {vox}");
    });
    assert_eq!(next, h.voxels);
}

#[test]
fn extremes_duplicates_constant_tiny_and_huge_values() {
    // All voxels identical: every distance is 0, rows fall back to uniform.
    let same = vec![0.25f32; 300 * 4];
    let h = build(&same, 4, &small_params(1));
    assert_eq!(h.calibration.uniform_fallback, 300);
    let graph = h.knn_with_distances(&same).unwrap();
    assert!(graph.sq_distances.iter().all(|&d| d == 0.0));
    // Values near 1e30 and 1e-30 give the same hierarchy as the same data near 1.
    let v = phantom([10, 10, 8], 5);
    let base = build(v.attributes_slice(), 5, &small_params(2));
    for scale in [2f32.powi(100), 2f32.powi(-100)] {
        let scaled: Vec<f32> = v.attributes_slice().iter().map(|x| x * scale).collect();
        let h = build(&scaled, 5, &small_params(2));
        assert_eq!(h.levels, base.levels, "scale {scale}");
    }
    // NaN input is rejected.
    let mut bad = v.attributes_slice().to_vec();
    bad[3] = f32::NAN;
    assert!(build_hierarchy(&bad, 5, None, &small_params(2), &NoProgress).is_err());
}

/// The hierarchy keeps the kNN neighbours only; the distances it measures again are the
/// build's, bit for bit, on every backend and through the rescaling of extreme values.
#[test]
fn knn_distances_measured_again_are_the_builds() {
    use hsne_volume::dr::knn::{self, KnnBackend};
    let v = phantom([14, 12, 10], 6);
    for (backend, scale) in [
        (KnnBackend::Hnsw, 1.0),
        (KnnBackend::Exact, 1.0),
        (KnnBackend::Descent, 1.0),
        (KnnBackend::Descent, 2f32.powi(110)),
    ] {
        let mut p = small_params(4);
        p.knn.backend = backend;
        // The descent's tree path, which permutes the points and maps them back.
        p.knn.descent.tree_from = 0;
        p.knn.descent.leaf_size = 2 * (p.knn.k + 1);
        let data: Vec<f32> = v.attributes_slice().iter().map(|x| x * scale).collect();
        let h = build(&data, 6, &p);
        assert!(
            h.knn.sq_distances.is_empty(),
            "the hierarchy holds no distances"
        );
        let measured = h.knn_with_distances(&data).unwrap();
        // What the chain was made from: the graph of the (rescaled) attributes.
        let rescale = if scale == 1.0 { 1.0 } else { 1.0 / scale };
        let rescaled: Vec<f32> = data.iter().map(|x| x * rescale).collect();
        let (want, _, _) = knn::build(&rescaled, 6, None, &p.knn, &NoProgress);
        assert_eq!(measured, want, "{backend:?} at scale {scale}");
        assert!(want.sq_distances.iter().any(|&d| d > 0.0));
        assert!(h.knn_with_distances(&data[6..]).is_err());
    }
}

/// Share of `a`'s level-1 landmarks (original voxels) that are landmarks of `b` too.
fn level1_shared(a: &Hierarchy, b: &Hierarchy) -> f64 {
    let theirs: std::collections::HashSet<u32> =
        b.levels[0].original_voxel.iter().copied().collect();
    let mine = &a.levels[0].original_voxel;
    mine.iter().filter(|v| theirs.contains(v)).count() as f64 / mine.len() as f64
}

#[test]
fn scales_that_are_not_powers_of_two_keep_the_landmarks() {
    // Powers of two are undone bit for bit (see the test above); any other scale changes the
    // rounding of every distance, so only near-ties among neighbours may change.
    let v = phantom([10, 10, 8], 5);
    let base = build(v.attributes_slice(), 5, &small_params(2));
    let reseeded = build(v.attributes_slice(), 5, &small_params(3));
    // Landmarks are the well-connected voxels, so even another seed shares most of them
    // (87 % here): the threshold must sit well above that. Measured: 100 % at every scale.
    let chance = level1_shared(&base, &reseeded);
    const SHARED: f64 = 0.97;
    assert!(
        chance < SHARED,
        "another seed shares {chance}: the test cannot tell"
    );
    for scale in [3.0f32, 0.1, 1e4, 7e-3, 3e13, 3e-14] {
        let scaled: Vec<f32> = v.attributes_slice().iter().map(|x| x * scale).collect();
        let h = build(&scaled, 5, &small_params(2));
        let shared = level1_shared(&base, &h);
        let back = level1_shared(&h, &base);
        eprintln!(
            "scale {scale}: {} vs {} level-1 landmarks, {:.1} % / {:.1} % shared \
             (another seed: {:.1} %)",
            h.levels[0].len(),
            base.levels[0].len(),
            100.0 * shared,
            100.0 * back,
            100.0 * chance
        );
        assert!(
            shared >= SHARED && back >= SHARED,
            "scale {scale}: {shared} / {back} of level-1 landmarks shared"
        );
    }
}

#[test]
fn tiny_inputs_k_at_least_n_and_degenerate_levels() {
    for n in [1usize, 2, 10] {
        let data: Vec<f32> = (0..n * 3).map(|i| i as f32).collect();
        let h = build(&data, 3, &HierarchyParams::default());
        assert_eq!(h.knn.k, n - 1);
        if n == 1 {
            assert_eq!(h.stopped, Some(StopReason::TooFewPoints));
            assert!(h.levels.is_empty());
        }
        // Whatever happens, it says why it stopped or built every level.
        assert!(h.stopped.is_some() || h.levels.len() == 3, "n={n}");
        if let Some(last) = h.levels.last() {
            assert!(!last.is_empty());
        }
    }
    // Two points: whichever way it ends, the reason is a clear sentence.
    let h = build(&[0.0, 1.0], 1, &HierarchyParams::default());
    if let Some(r) = &h.stopped {
        assert!(r.to_string().contains("landmark"), "{r}");
    }
}

#[test]
fn cache_round_trip_and_damage_detection() {
    let v = phantom([10, 9, 8], 4);
    let h = build(v.attributes_slice(), 4, &small_params(5));
    let dir = common::tempdir();
    let path = dir.path().join("h.hsne");
    cache::save(&h, 42, &path).unwrap();
    assert_eq!(cache::load(&path, 42).unwrap(), h);
    assert!(matches!(
        cache::load(&path, 43),
        Err(cache::CacheError::Stale { .. })
    ));
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(
        cache::load(&path, 42),
        Err(cache::CacheError::Corrupt { .. })
    ));
    bytes.truncate(middle);
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(
        cache::load(&path, 42),
        Err(cache::CacheError::Corrupt { .. })
    ));
    assert!(matches!(
        cache::load(&dir.path().join("none"), 42),
        Err(cache::CacheError::Missing(_))
    ));
}

#[test]
fn preprocess_caches_and_rebuilds_a_damaged_cache() {
    let dir = common::tempdir();
    let c = dir.path().to_str().unwrap();
    let args = [
        "preprocess",
        "phantom",
        "--dims",
        "12,10,9",
        "--channels",
        "6",
        "--knn",
        "20",
        "--cache",
        c,
        "--json",
    ];
    let first = common::run(&args);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(j["cached"], false);
    assert_eq!(j["levels"][0]["points"], 1080);
    assert!(j["levels"][1]["points"].as_u64().unwrap() > 0);
    assert!(j["levels"][0]["knn_recall"].as_f64().unwrap() > 0.9);
    assert!(j["levels"][1]["seconds"]["influence_walks"].is_number());
    let second = common::run(&args);
    let j2: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(j2["cached"], true);
    assert_eq!(j2["levels"], {
        let mut l = j["levels"].clone();
        for e in l.as_array_mut().unwrap() {
            e["seconds"] = serde_json::Value::Null;
            // The embeddings come from the cache too: same values, no build time.
            if e["embedding"].is_object() {
                e["embedding"]["seconds"] = serde_json::Value::Null;
                e["embedding"]["cached"] = serde_json::Value::Bool(true);
            }
        }
        l
    });
    // Damage the file: it is detected and rebuilt.
    let file = j["cache_file"].as_str().unwrap();
    let mut bytes = std::fs::read(file).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0x55;
    std::fs::write(file, &bytes).unwrap();
    let third = common::run(&args);
    let stderr = String::from_utf8_lossy(&third.stderr);
    assert!(
        stderr.contains("corrupt") && stderr.contains("rebuilding"),
        "{stderr}"
    );
    let j3: serde_json::Value = serde_json::from_slice(&third.stdout).unwrap();
    assert_eq!(j3["cached"], false);
}

#[test]
fn a_level_with_one_landmark_or_none_stops_the_hierarchy_clearly() {
    use hsne_volume::dr::hsne::{build_levels, HsneParams};
    use hsne_volume::dr::sparse::Csr;
    let n = 50u32;
    // A star: every leaf steps to the hub, the hub to any leaf. After 15 (odd) steps every
    // walk from a leaf sits on the hub, so the hub is the only landmark.
    let mut rows = vec![(1..n)
        .map(|l| (l, 1.0 / (n - 1) as f32))
        .collect::<Vec<_>>()];
    rows.extend((1..n).map(|_| vec![(0u32, 1.0f32)]));
    let star = Csr::from_rows(rows, n as usize);
    let levels = build_levels(star, &HsneParams::default(), &NoProgress);
    assert_eq!(levels.levels.len(), 1);
    assert_eq!(levels.levels[0].original_voxel, vec![0]);
    let reason = levels.stopped.expect("stops after one landmark");
    assert_eq!(reason, StopReason::SingleLandmark { scale: 1 });
    assert!(reason.to_string().contains("single landmark"), "{reason}");
    // A directed cycle: every point ends exactly 15 walks, never more than 22: no landmark.
    let cycle = Csr::from_rows(
        (0..n).map(|i| vec![((i + 1) % n, 1.0f32)]).collect(),
        n as usize,
    );
    let levels = build_levels(cycle, &HsneParams::default(), &NoProgress);
    assert!(levels.levels.is_empty());
    let reason = levels.stopped.expect("stops without landmarks");
    assert_eq!(reason, StopReason::NoLandmarks { scale: 1 });
    assert!(reason.to_string().contains("no landmarks"), "{reason}");
}
