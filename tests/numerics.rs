//! Numerical hardening: parameters and inputs that would hang, panic or silently give a wrong
//! result are refused with a clear error, and a diverging t-SNE stops at once.

mod common;

use hsne_volume::dr::embedding::embed_level;
use hsne_volume::dr::hierarchy::HierarchyError;
use hsne_volume::dr::knn::KnnGraph;
use hsne_volume::dr::markov::{calibrate_row, transition_matrix, CalibrationError};
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::tsne::{affinities_from_transition, embed, Repulsion, TsneError, TsneParams};
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;

/// Row-normalised sparse transition matrix over `n` points, `per_row` entries per row.
fn transition(n: usize, per_row: usize) -> Csr {
    let rows = (0..n)
        .map(|i| {
            (1..=per_row)
                .map(|s| (((i + s * s) % n) as u32, 1.0 / per_row as f32))
                .collect()
        })
        .collect();
    Csr::from_rows(rows, n)
}

/// A tiny deterministic start: points on a 10-wide grid of pitch 1e-4.
fn grid(n: usize) -> Vec<[f32; 2]> {
    (0..n)
        .map(|i| [1e-4 * (i % 10) as f32, 1e-4 * (i / 10) as f32])
        .collect()
}

fn short() -> TsneParams {
    TsneParams {
        exaggeration_iterations: 50,
        iterations: 100,
        ..TsneParams::default()
    }
}

fn phantom_hierarchy() -> (Vec<f32>, usize, hsne_volume::dr::Hierarchy) {
    let mut v = generate(&PhantomParams {
        dims: [8, 8, 8],
        channels: 4,
        seed: 2,
    })
    .unwrap();
    v.normalise(Normalisation::MinMax);
    let mut hp = HierarchyParams::default();
    hp.knn.k = 20;
    hp.hsne.scales = 2;
    let (h, _) = build_hierarchy(v.attributes_slice(), 4, None, &hp, &NoProgress).unwrap();
    (v.attributes_slice().to_vec(), 4, h)
}

#[test]
fn bad_learning_rates_and_other_broken_tsne_settings_are_refused() {
    let p = affinities_from_transition(&transition(40, 4));
    let run = |params: TsneParams| embed(&p, &grid(40), &params, "t", &NoProgress);
    for lr in [0.0, -1.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = run(TsneParams {
            learning_rate: Some(lr),
            ..short()
        })
        .expect_err("refused");
        assert!(
            matches!(
                err,
                TsneError::BadParameter {
                    name: "learning rate",
                    ..
                }
            ),
            "{lr}: {err}"
        );
        assert!(err.to_string().contains("learning rate"), "{err}");
    }
    let broken = [
        TsneParams {
            exaggeration: f64::NAN,
            ..short()
        },
        TsneParams {
            exaggeration: 0.0,
            ..short()
        },
        TsneParams {
            momentum: 1.0,
            ..short()
        },
        TsneParams {
            exaggeration_momentum: f64::NAN,
            ..short()
        },
        TsneParams {
            theta: -0.5,
            ..short()
        },
        TsneParams {
            min_gain: f64::INFINITY,
            ..short()
        },
        TsneParams {
            iterations: usize::MAX,
            ..short()
        },
    ];
    for params in broken {
        let err = run(params).expect_err("refused");
        assert!(matches!(err, TsneError::BadParameter { .. }), "{err}");
    }
    // The documented default and a valid explicit rate still run.
    run(short()).unwrap();
    run(TsneParams {
        learning_rate: Some(10.0),
        ..short()
    })
    .unwrap();
    // embed_level refuses it too, before computing any affinity.
    let (attrs, _, h) = phantom_hierarchy();
    let bad = TsneParams {
        learning_rate: Some(f64::NAN),
        ..short()
    };
    let err = embed_level(&h, &attrs, 1, &bad, &NoProgress).unwrap_err();
    assert!(matches!(err, TsneError::BadParameter { .. }), "{err}");
}

#[test]
fn the_cli_refuses_a_bad_learning_rate_at_parse_time() {
    let dir = common::tempdir();
    let cache = dir.path().to_string_lossy().to_string();
    for lr in ["0", "-3", "nan", "inf"] {
        let flag = format!("--learning-rate={lr}");
        let out = common::run(&[
            "preprocess",
            "phantom",
            "--dims",
            "6,6,6",
            "--levels",
            "1",
            "--cache",
            &cache,
            &flag,
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--learning-rate {lr} accepted");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            stderr.contains("--learning-rate") && stderr.contains("finite number above 0"),
            "{stderr}"
        );
    }
}

#[test]
fn a_diverging_optimisation_stops_at_once_in_release_builds_too() {
    let p = affinities_from_transition(&transition(200, 6));
    for (repulsion, lr) in [
        (Repulsion::BarnesHut, 1e30),
        (Repulsion::Fft, 1e30),
        (Repulsion::BarnesHut, 1e300),
        (Repulsion::Fft, 1e300),
    ] {
        let params = TsneParams {
            learning_rate: Some(lr),
            exaggeration_iterations: 250,
            iterations: 750,
            repulsion,
            ..TsneParams::default()
        };
        params.validate().expect("finite and positive: valid");
        let clock = std::time::Instant::now();
        let err = embed(&p, &grid(200), &params, "t", &NoProgress).unwrap_err();
        eprintln!("{repulsion:?} {lr:e}: {err} after {:?}", clock.elapsed());
        match err {
            TsneError::Diverged { iteration } => assert!(
                iteration <= 5,
                "{repulsion:?} {lr:e}: noticed only at iteration {iteration} of 1000"
            ),
            e => panic!("{repulsion:?} {lr:e}: expected Diverged, got {e}"),
        }
    }
}

#[test]
fn perplexity_outside_one_to_k_is_refused() {
    let data: Vec<f32> = (0..200 * 3)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    let with = |perplexity: Option<f64>, k: usize| {
        let mut p = HierarchyParams::default();
        p.knn.k = k;
        p.hsne.scales = 2;
        p.perplexity = perplexity;
        build_hierarchy(&data, 3, None, &p, &NoProgress)
    };
    for bad in [30.5, 100.0, 0.99, 0.0, -5.0, f64::NAN, f64::INFINITY] {
        let err = with(Some(bad), 30).expect_err("refused");
        assert!(
            matches!(
                err,
                HierarchyError::Calibration(CalibrationError::Perplexity { k: 30, .. })
            ),
            "{bad}: {err}"
        );
        assert!(err.to_string().contains("perplexity"), "{err}");
    }
    // The bounds themselves are valid.
    for good in [1.0, 10.0, 30.0] {
        let (h, _) = with(Some(good), 30).unwrap();
        assert!(h.calibration.converged > 0, "{good}: {:?}", h.calibration);
    }
    // k is the one used: at most N − 1 (here 9 of 10 voxels).
    let p = HierarchyParams {
        perplexity: Some(12.0),
        ..HierarchyParams::default()
    };
    let err = build_hierarchy(&data[..30], 3, None, &p, &NoProgress).unwrap_err();
    assert!(
        matches!(
            err,
            HierarchyError::Calibration(CalibrationError::Perplexity { k: 9, .. })
        ),
        "{err}"
    );
    // The default k/3 is raised to 1 for k < 3 (documented), not refused.
    for k in [1, 2] {
        with(None, k).unwrap();
    }
    // The calibration itself refuses it as well.
    let graph = KnnGraph {
        n: 2,
        k: 1,
        neighbours: vec![1, 0],
        sq_distances: vec![1.0, 1.0],
    };
    let err = transition_matrix(&graph, 2.0).unwrap_err();
    assert!(
        matches!(err, CalibrationError::Perplexity { k: 1, .. }),
        "{err}"
    );
    let mut out = [0.0; 3];
    assert!(calibrate_row(&[1.0, 2.0, 3.0], 3.5, &mut out).is_err());
    assert!(calibrate_row(&[1.0, 2.0, 3.0], 0.5, &mut out).is_err());
}

#[test]
fn nan_infinite_or_negative_distances_never_reach_the_binary_search() {
    let mut out = [0.0; 4];
    for bad in [f32::NAN, f32::INFINITY, -1.0] {
        let err = calibrate_row(&[0.5, 1.0, bad, 2.0], 2.0, &mut out).unwrap_err();
        match err {
            CalibrationError::Distance {
                point: None,
                neighbour: 2,
                value,
            } => assert!(value.to_bits() == bad.to_bits(), "{value}"),
            e => panic!("{bad}: {e}"),
        }
    }
    // Through the whole matrix the error names the point.
    let mut graph = KnnGraph {
        n: 3,
        k: 2,
        neighbours: vec![1, 2, 0, 2, 0, 1],
        sq_distances: vec![1.0, 2.0, 1.0, 3.0, 2.0, 3.0],
    };
    transition_matrix(&graph, 1.5).unwrap();
    graph.sq_distances[3] = f32::NAN;
    let err = transition_matrix(&graph, 1.5).unwrap_err();
    assert!(
        matches!(
            err,
            CalibrationError::Distance {
                point: Some(1),
                neighbour: 1,
                value
            } if value.is_nan()
        ),
        "{err}"
    );
    assert!(
        err.to_string().contains("neighbour 1 of point 1") && err.to_string().contains("NaN"),
        "{err}"
    );
}
