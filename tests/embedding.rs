//! t-SNE of levels: extremes, determinism, cache, quality on the phantom, export.

mod common;

use hsne_volume::dr::cache::{self, CacheError};
use hsne_volume::dr::embedding::{embed_level, knn_classifier_accuracy, LevelView};
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::tsne::{
    affinities_from_transition, embed, pca_initialisation, Embedding, Repulsion, TsneError,
    TsneParams,
};
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;

const METHODS: [Repulsion; 2] = [Repulsion::BarnesHut, Repulsion::Fft];

/// The KL estimate is not clamped: with exact Z it is ≥ 0, but Z comes from the approximate
/// repulsion, whose relative error at the defaults is below 1 % (the unit test
/// `fft_and_barnes_hut_agree_on_forces`), which moves the estimate by at most ln 0.99.
const KL_FLOOR: f64 = -0.0101;

fn short(repulsion: Repulsion) -> TsneParams {
    TsneParams {
        exaggeration_iterations: 50,
        iterations: 100,
        repulsion,
        ..TsneParams::default()
    }
}

fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(f)
}

/// Row-normalised random sparse transition matrix over `n` points with `per_row` entries.
fn random_transition(n: usize, per_row: usize, seed: u64) -> Csr {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let rows = (0..n)
        .map(|i| {
            let mut r: Vec<(u32, f32)> = (0..per_row.min(n.saturating_sub(1)))
                .map(|_| {
                    let mut j = (next() % n as u64) as u32;
                    if j as usize == i {
                        j = ((i + 1) % n) as u32;
                    }
                    (j, 1.0 + (next() % 100) as f32)
                })
                .collect();
            let s: f32 = r.iter().map(|e| e.1).sum();
            r.iter_mut().for_each(|e| e.1 /= s);
            r
        })
        .collect();
    Csr::from_rows(rows, n)
}

fn spiral(n: usize) -> Vec<[f32; 2]> {
    (0..n)
        .map(|i| {
            let a = i as f32 * 2.399;
            let r = 1e-4 * (1.0 + i as f32).sqrt() / (n as f32).sqrt();
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

fn all_finite(e: &Embedding) -> bool {
    e.positions
        .iter()
        .all(|p| p[0].is_finite() && p[1].is_finite())
}

#[test]
fn one_two_and_three_points() {
    for method in METHODS {
        for n in 1..=3 {
            let p = affinities_from_transition(&random_transition(n, 2, 1));
            let e = embed(&p, &spiral(n), &short(method), "t", &NoProgress).unwrap();
            assert_eq!(e.positions.len(), n);
            assert!(all_finite(&e), "{method:?} n={n}: {:?}", e.positions);
            eprintln!("{method:?} n={n}: KL {}", e.kl_divergence);
            assert!(e.kl_divergence.is_finite() && e.kl_divergence >= KL_FLOOR);
            if n >= 2 {
                assert_ne!(e.positions[0], e.positions[1], "{method:?} n={n}");
            }
        }
    }
}

#[test]
fn identical_points_spread_out_and_stay_finite() {
    let attrs = vec![0.25f32; 200 * 5];
    let init = pca_initialisation(&attrs, 5, 7);
    // Everyone equally similar to everyone: uniform P.
    let n = 200;
    let rows = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| j != i)
                .map(|j| (j as u32, 1.0 / (n - 1) as f32))
                .collect()
        })
        .collect();
    let p = affinities_from_transition(&Csr::from_rows(rows, n));
    for method in METHODS {
        let e = embed(&p, &init, &short(method), "t", &NoProgress).unwrap();
        assert!(all_finite(&e));
        let distinct: std::collections::HashSet<[u32; 2]> = e
            .positions
            .iter()
            .map(|p| [p[0].to_bits(), p[1].to_bits()])
            .collect();
        assert_eq!(
            distinct.len(),
            n,
            "{method:?}: points stayed on top of each other"
        );
    }
}

#[test]
fn isolated_rows_and_a_huge_spread_of_affinities() {
    let n = 300;
    let t = random_transition(n, 8, 3);
    // Rows 0..50 isolated (no transitions in either direction), and values from 1e-30 to 1.
    let rows: Vec<Vec<(u32, f32)>> = (0..n)
        .map(|i| {
            if i < 50 {
                return Vec::new();
            }
            let (cs, vs) = t.row(i);
            cs.iter()
                .zip(vs)
                .filter(|(&c, _)| c >= 50)
                .enumerate()
                .map(|(k, (&c, &v))| (c, v * 10f32.powi(-((k * 7) as i32 % 31))))
                .collect()
        })
        .collect();
    let p = affinities_from_transition(&Csr::from_rows(rows, n));
    assert!(p.vals.iter().any(|&v| v < 1e-25) && p.vals.iter().any(|&v| v > 1e-4));
    for method in METHODS {
        let e = embed(&p, &spiral(n), &short(method), "t", &NoProgress).unwrap();
        assert!(all_finite(&e), "{method:?}");
        eprintln!("{method:?}: KL {}", e.kl_divergence);
        assert!(
            e.kl_divergence.is_finite() && e.kl_divergence >= KL_FLOOR,
            "{method:?}: KL {}",
            e.kl_divergence
        );
    }
}

#[test]
fn bad_affinities_and_shapes_are_errors() {
    let p = affinities_from_transition(&random_transition(10, 3, 1));
    let err = embed(&p, &spiral(9), &short(Repulsion::Auto), "t", &NoProgress).unwrap_err();
    assert!(matches!(err, TsneError::Shape { .. }), "{err}");
    let mut bad = p.clone();
    bad.vals[3] = f32::NAN;
    let err = embed(&bad, &spiral(10), &short(Repulsion::Auto), "t", &NoProgress).unwrap_err();
    assert!(matches!(err, TsneError::BadAffinity { .. }), "{err}");
    bad.vals[3] = -1.0;
    let err = embed(&bad, &spiral(10), &short(Repulsion::Auto), "t", &NoProgress).unwrap_err();
    assert!(err.to_string().contains("non-negative"), "{err}");
}

#[test]
fn same_p_and_seed_give_identical_embeddings_on_one_and_two_threads() {
    let p = affinities_from_transition(&random_transition(3000, 15, 5));
    for method in METHODS {
        let params = short(method);
        let one = on_threads(1, || {
            embed(&p, &spiral(3000), &params, "t", &NoProgress).unwrap()
        });
        let two = on_threads(2, || {
            embed(&p, &spiral(3000), &params, "t", &NoProgress).unwrap()
        });
        assert_eq!(one, two, "{method:?}");
    }
}

#[test]
fn embedding_cache_round_trip_and_damage_detection() {
    let dir = common::tempdir();
    let params = short(Repulsion::BarnesHut);
    let p = affinities_from_transition(&random_transition(100, 5, 2));
    let e = embed(&p, &spiral(100), &params, "t", &NoProgress).unwrap();
    let key = cache::embedding_key(42, 1, &params);
    let path = cache::embedding_path_for(dir.path(), 1, key);
    cache::save_embedding(&e, &params, key, &path).unwrap();
    assert_eq!(cache::load_embedding(&path, key).unwrap(), e);
    let other = cache::embedding_key(42, 1, &short(Repulsion::Fft));
    assert_ne!(other, key);
    assert!(matches!(
        cache::load_embedding(&path, other),
        Err(CacheError::Stale { .. })
    ));
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 5;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(
        cache::load_embedding(&path, key),
        Err(CacheError::Corrupt { .. })
    ));
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(
        cache::load_embedding(&path, key),
        Err(CacheError::Corrupt { .. })
    ));
}

#[test]
fn phantom_levels_keep_classes_apart_in_2d() {
    let mut v = generate(&PhantomParams {
        dims: [16, 16, 16],
        channels: 12,
        seed: 4,
    })
    .unwrap();
    v.normalise(Normalisation::MinMax);
    let mut hp = HierarchyParams::default();
    hp.knn.k = 30;
    hp.hsne.scales = 3;
    let (h, _) = build_hierarchy(
        v.attributes_slice(),
        v.channel_count(),
        Some(v.dims()),
        &hp,
        &NoProgress,
    )
    .unwrap();
    let labels = v.labels().unwrap();
    for level in 0..=h.levels.len() {
        let view = LevelView::new(&h, level).unwrap();
        let own: Vec<u32> = (0..view.len())
            .map(|i| labels[view.original_voxel(i) as usize])
            .collect();
        let (e, _) = embed_level(
            &h,
            v.attributes_slice(),
            level,
            &TsneParams::default(),
            &NoProgress,
        )
        .unwrap();
        assert!(all_finite(&e));
        let flat: Vec<f32> = e.positions.iter().flatten().copied().collect();
        let in_2d = knn_classifier_accuracy(&flat, 2, &own, 10);
        let in_hd = knn_classifier_accuracy(
            &view.attributes(v.attributes_slice()),
            v.channel_count(),
            &own,
            10,
        );
        assert!(
            in_2d > 0.9 && in_2d > in_hd - 0.05,
            "level {level}: 2D accuracy {in_2d}, attribute space {in_hd}"
        );
        assert!(
            e.kl_divergence > 0.0 && e.kl_divergence < 5.0,
            "KL {}",
            e.kl_divergence
        );
    }
    assert!(LevelView::new(&h, h.levels.len() + 1).is_none());
}

fn npy_shape(path: &std::path::Path) -> (String, String) {
    let bytes = std::fs::read(path).unwrap();
    let header = String::from_utf8_lossy(&bytes[10..128.min(bytes.len())]).to_string();
    let descr = header
        .split("'descr': '")
        .nth(1)
        .unwrap()
        .split('\'')
        .next()
        .unwrap();
    let shape = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    (descr.to_string(), shape.to_string())
}

#[test]
fn export_writes_a_level_for_other_tools() {
    let dir = common::tempdir();
    let d = dir.path();
    let out = |name: &str| d.join(name).to_string_lossy().to_string();
    let cache = out("cache");
    let args = [
        "export",
        "phantom",
        "--dims",
        "12,12,12",
        "--levels",
        "2",
        "--level",
        "1",
        "--cache",
        &cache,
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
    ];
    let (emb, lm, w, lab) = (out("e.npy"), out("l.npy"), out("w.npy"), out("labels.npy"));
    let mut all: Vec<&str> = args.to_vec();
    all.extend([
        "--embedding",
        &emb,
        "--landmarks",
        &lm,
        "--weights",
        &w,
        "--labels",
        &lab,
    ]);
    let r = common::run(&all);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (descr, shape) = npy_shape(&d.join("e.npy"));
    assert_eq!(descr, "<f4");
    let landmarks: usize = shape.split(',').next().unwrap().trim().parse().unwrap();
    assert!(shape.ends_with(", 2"), "{shape}");
    assert!(landmarks > 10 && landmarks < 1728, "{shape}");
    assert_eq!(
        npy_shape(&d.join("l.npy")),
        ("<i8".into(), format!("{landmarks},"))
    );
    assert_eq!(
        npy_shape(&d.join("w.npy")),
        ("<f4".into(), format!("{landmarks},"))
    );
    assert_eq!(
        npy_shape(&d.join("labels.npy")),
        ("<i4".into(), "1728,".into())
    );
    // A level that does not exist is a clear error.
    let mut bad: Vec<&str> = args.to_vec();
    bad[7] = "9";
    bad.extend(["--embedding", &emb]);
    common::assert_clean_failure(&common::run(&bad), "--level 9 does not exist");
}
