//! A hierarchy build that is killed resumes from its checkpoints, and the resumed hierarchy is
//! bit-identical to an uninterrupted build (issue 19, item 5).

mod common;

use hsne_volume::dr::cache;
use hsne_volume::dr::checkpoint::{Checkpoints, Stage};
use hsne_volume::dr::hierarchy::{build_hierarchy_with, FinishedStages, StageStore};
use hsne_volume::dr::hsne::{LandmarkLevel, LevelSeconds};
use hsne_volume::dr::knn::{KnnGraph, KnnReport};
use hsne_volume::dr::markov::CalibrationReport;
use hsne_volume::dr::progress::Progress;
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn preprocess_args(cache: &Path) -> Vec<String> {
    let cache = cache.to_str().unwrap().to_string();
    [
        "preprocess",
        "phantom",
        "--dims",
        "18,16,14",
        "--channels",
        "5",
        "--knn",
        "15",
        "--no-embed",
        "--cache",
        &cache,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Files in `dir` whose names start with `prefix`, sorted.
fn files(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .collect();
    found.sort();
    found
}

/// Runs `preprocess` until it prints a note containing `pause_at`, then kills it (SIGKILL),
/// and returns what it printed.
fn kill_after(args: &[String], pause_at: &str) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(args)
        .env("HSNE_VOLUME_PAUSE_AFTER_NOTE", pause_at)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let mut printed = String::new();
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        printed.push_str(&line);
        printed.push('\n');
        if line.contains("waiting to be killed") {
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        printed.contains("waiting to be killed"),
        "the build never reached {pause_at:?}: {printed}"
    );
    printed
}

#[test]
fn a_build_killed_after_any_stage_resumes_to_the_uninterrupted_hierarchy() {
    let whole = common::tempdir();
    let args = preprocess_args(whole.path());
    let out = Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference = files(whole.path(), "hierarchy-");
    assert_eq!(reference.len(), 1, "{reference:?}");
    assert!(
        files(whole.path(), "checkpoint-").is_empty(),
        "a finished build leaves no checkpoints"
    );
    let reference_bytes = std::fs::read(&reference[0]).unwrap();

    for (stage, resumed) in [
        ("the kNN graph is saved", "kNN graph"),
        ("the Markov chain is saved", "kNN graph, Markov chain"),
        (
            "the level 2 is saved",
            "kNN graph, Markov chain, level 1, level 2",
        ),
    ] {
        let dir = common::tempdir();
        let args = preprocess_args(dir.path());
        kill_after(&args, stage);
        assert!(
            files(dir.path(), "hierarchy-").is_empty(),
            "killed before the hierarchy was saved"
        );
        assert!(!files(dir.path(), "checkpoint-").is_empty());
        let out = Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(
            stderr.contains(&format!(
                "resuming the hierarchy build from its checkpoints: {resumed}\n"
            )),
            "after {stage:?}: {stderr}"
        );
        let built = files(dir.path(), "hierarchy-");
        assert_eq!(built.len(), 1);
        assert_eq!(
            built[0].file_name(),
            reference[0].file_name(),
            "same key after {stage:?}"
        );
        assert!(
            std::fs::read(&built[0]).unwrap() == reference_bytes,
            "the hierarchy resumed after {stage:?} differs from the uninterrupted one"
        );
        assert!(files(dir.path(), "checkpoint-").is_empty());
    }
}

fn data() -> (Vec<f32>, HierarchyParams) {
    let (n, d) = (700, 4);
    let data: Vec<f32> = (0..n * d)
        .map(|i| ((i * 7919 % 1013) as f32 / 101.0).sin() + (i % d) as f32)
        .collect();
    let mut p = HierarchyParams::default();
    p.knn.k = 12;
    p.hsne.scales = 4;
    (data, p)
}

#[test]
fn damaged_or_stale_checkpoints_are_rebuilt_to_the_same_hierarchy() {
    let (data, params) = data();
    let (reference, _) = build_hierarchy(&data, 4, None, &params, &NoProgress).unwrap();
    let dir = common::tempdir();
    let checkpoints = Checkpoints::new(dir.path(), 42, true);
    let (first, _) =
        build_hierarchy_with(&data, 4, None, &params, &checkpoints, &NoProgress).unwrap();
    assert_eq!(first, reference);
    let levels = reference.levels.len();
    assert!(levels >= 2, "the test needs two levels, got {levels}");
    for stage in [Stage::KnnGraph, Stage::MarkovChain, Stage::Level(1)] {
        assert!(checkpoints.path(stage).exists(), "{stage} not saved");
    }

    // Every stage present: nothing is rebuilt and the result is the same.
    let (all, seconds) =
        build_hierarchy_with(&data, 4, None, &params, &checkpoints, &NoProgress).unwrap();
    assert_eq!(all, reference);
    assert_eq!(seconds.knn, 0.0, "the kNN graph came from its checkpoint");
    assert_eq!(seconds.levels.len(), levels);
    assert!(
        seconds.levels.iter().all(|s| *s == LevelSeconds::default()),
        "every level came from its checkpoint"
    );

    // A damaged level 1 (one flipped byte): it and the levels above it are rebuilt.
    let path = checkpoints.path(Stage::Level(1));
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() - 3;
    bytes[at] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let (damaged, seconds) =
        build_hierarchy_with(&data, 4, None, &params, &checkpoints, &NoProgress).unwrap();
    assert_eq!(damaged, reference);
    assert!(
        seconds.levels.iter().all(|s| s.landmark_walks > 0.0),
        "every level rebuilt: {seconds:?}"
    );

    // Another key's files are stale here, and a truncated kNN graph is refused.
    let other = Checkpoints::new(dir.path(), 43, true);
    std::fs::copy(
        checkpoints.path(Stage::KnnGraph),
        other.path(Stage::KnnGraph),
    )
    .unwrap();
    assert!(matches!(
        other.load_knn(700),
        Err(cache::CacheError::Stale { .. })
    ));
    let knn = std::fs::read(checkpoints.path(Stage::KnnGraph)).unwrap();
    std::fs::write(checkpoints.path(Stage::KnnGraph), &knn[..knn.len() / 2]).unwrap();
    assert!(matches!(
        checkpoints.load_knn(700),
        Err(cache::CacheError::Corrupt { .. })
    ));
    let (truncated, _) =
        build_hierarchy_with(&data, 4, None, &params, &checkpoints, &NoProgress).unwrap();
    assert_eq!(truncated, reference);

    // Not resuming (--rebuild) ignores what is there.
    let rebuild = Checkpoints::new(dir.path(), 42, false);
    let (fresh, seconds) =
        build_hierarchy_with(&data, 4, None, &params, &rebuild, &NoProgress).unwrap();
    assert_eq!(fresh, reference);
    assert!(seconds.knn > 0.0 && seconds.levels.iter().all(|s| s.landmark_walks > 0.0));
    checkpoints.clear(levels);
    other.clear(levels);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// Checkpoints whose kNN graph file is damaged while the levels are built, after the build
/// let go of the graph in memory.
struct LosesKnnDuringLevels(Checkpoints);

impl StageStore for LosesKnnDuringLevels {
    fn resume(&self, voxels: usize, progress: &dyn Progress) -> FinishedStages {
        self.0.resume(voxels, progress)
    }
    fn keep_knn(&self, graph: &KnnGraph, report: &KnnReport, progress: &dyn Progress) -> bool {
        self.0.keep_knn(graph, report, progress)
    }
    fn knn_back(&self, voxels: usize, progress: &dyn Progress) -> Option<(KnnGraph, KnnReport)> {
        self.0.knn_back(voxels, progress)
    }
    fn keep_chain(&self, t0: &Csr, calibration: &CalibrationReport, progress: &dyn Progress) {
        self.0.keep_chain(t0, calibration, progress)
    }
    fn keep_level(&self, scale: usize, level: &LandmarkLevel, progress: &dyn Progress) {
        self.0.keep_level(scale, level, progress);
        std::fs::write(self.0.path(Stage::KnnGraph), b"damaged").unwrap();
    }
}

/// The kNN graph is let go while the levels are built and read back from its checkpoint
/// after them; when that file is damaged meanwhile, the graph is built again: the hierarchy is
/// the one built in memory either way.
#[test]
fn a_knn_graph_lost_during_the_levels_is_built_again() {
    let (data, params) = data();
    let (reference, _) = build_hierarchy(&data, 4, None, &params, &NoProgress).unwrap();
    let dir = common::tempdir();
    let store = LosesKnnDuringLevels(Checkpoints::new(dir.path(), 7, false));
    let (rebuilt, seconds) =
        build_hierarchy_with(&data, 4, None, &params, &store, &NoProgress).unwrap();
    assert_eq!(rebuilt, reference);
    assert!(seconds.knn > 0.0);
    assert!(
        store.0.knn_back(700, &NoProgress).is_none(),
        "the file was damaged"
    );
}

/// A resumed build is the uninterrupted one down to the kNN report's recall, which JSON alone
/// gives back one ulp off for some values.
#[test]
fn the_knn_checkpoint_keeps_the_recall_bit_for_bit() {
    let dir = common::tempdir();
    let checkpoints = Checkpoints::new(dir.path(), 7, true);
    let graph = KnnGraph {
        n: 3,
        k: 1,
        neighbours: vec![1, 0, 1],
        sq_distances: vec![0.5, 0.5, 2.0],
    };
    for recall in [0.9335777777777776, 0.934, 1.0 / 3.0, f64::MIN_POSITIVE] {
        let report = KnnReport {
            k: 1,
            exact: false,
            recall,
            recall_sample: 3,
        };
        checkpoints.save_knn(&graph, &report).unwrap();
        let (back, back_report) = checkpoints.load_knn(3).unwrap();
        assert_eq!(back, graph);
        assert_eq!(back_report.recall.to_bits(), recall.to_bits(), "{recall}");
    }
}
