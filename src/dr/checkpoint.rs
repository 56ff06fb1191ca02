//! Checkpoints of an unfinished hierarchy build, so that a build stopped by Ctrl-C, the OOM
//! killer or a power cut resumes from its last finished stage instead of starting over.
//!
//! Each finished stage is written as its own file beside the hierarchy's cache file, under the
//! hierarchy's key and in the cache's format (magic `HSNECKP\0`, version, key, length, CRC,
//! written atomically): the kNN graph, the scale-0 Markov chain with its calibration report,
//! and each landmark level. A stage resumed from its file is bit-identical to the stage built
//! again (every stage is a deterministic function of the ones before it and the key), so the
//! resumed hierarchy is the uninterrupted one. The files are removed once the whole hierarchy
//! is saved.

use super::cache::{
    check_knn, check_level, get_csr, get_json, get_knn, get_level, put_csr, put_json, put_knn,
    put_level, read_file, write_file, CacheError, PayloadReader, PayloadWriter,
};
use super::hierarchy::{FinishedChain, FinishedStages, StageStore};
use super::hsne::LandmarkLevel;
use super::knn::{KnnGraph, KnnReport};
use super::markov::CalibrationReport;
use super::progress::Progress;
use super::sparse::Csr;
use std::path::{Path, PathBuf};

const CHECKPOINT_MAGIC: &[u8; 8] = b"HSNECKP\0";

/// The kNN report as its checkpoint keeps it: JSON does not give every f64 back bit for bit
/// (0.9335777777777776 came back one ulp off), and a resumed hierarchy must be the
/// uninterrupted one, so the recall's bits go beside it. Checkpoints written without them
/// still load.
#[derive(serde::Serialize, serde::Deserialize)]
struct KeptReport {
    #[serde(flatten)]
    report: KnnReport,
    #[serde(default)]
    recall_bits: Option<u64>,
}

/// One build's checkpoint files: in `dir`, under the hierarchy key `key`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpoints {
    dir: PathBuf,
    key: u64,
    resume: bool,
}

/// A finished stage of a build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The kNN graph of the voxels and its recall report.
    KnnGraph,
    /// The scale-0 Markov chain.
    MarkovChain,
    /// How the scale-0 rows were calibrated (beside the chain, so a resume past the chain
    /// need not read it).
    Calibration,
    /// Landmark level `n` (1-based).
    Level(usize),
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::KnnGraph => write!(f, "kNN graph"),
            Self::MarkovChain => write!(f, "Markov chain"),
            Self::Calibration => write!(f, "calibration"),
            Self::Level(n) => write!(f, "level {n}"),
        }
    }
}

impl Stage {
    fn file_tag(self) -> String {
        match self {
            Self::KnnGraph => "knn".into(),
            Self::MarkovChain => "chain".into(),
            Self::Calibration => "calibration".into(),
            Self::Level(n) => format!("level{n}"),
        }
    }
}

impl Checkpoints {
    /// The checkpoints of the hierarchy keyed `key` in the cache folder `dir`; with `resume`
    /// false the stages found there are ignored (and overwritten), as `--rebuild` asks.
    pub fn new(dir: &Path, key: u64, resume: bool) -> Self {
        Self {
            dir: dir.to_path_buf(),
            key,
            resume,
        }
    }

    /// The file of `stage`.
    pub fn path(&self, stage: Stage) -> PathBuf {
        self.dir.join(format!(
            "checkpoint-{:016x}-{}.hsck",
            self.key,
            stage.file_tag()
        ))
    }

    fn write(
        &self,
        stage: Stage,
        payload: impl FnOnce(&mut PayloadWriter) -> std::io::Result<()>,
    ) -> Result<(), CacheError> {
        write_file(&self.path(stage), CHECKPOINT_MAGIC, self.key, |w| {
            put_json(w, &stage.to_string())?;
            payload(w)
        })
    }

    fn read<T>(
        &self,
        stage: Stage,
        parse: impl FnOnce(&mut PayloadReader, u64) -> std::io::Result<T>,
    ) -> Result<T, CacheError> {
        let path = self.path(stage);
        read_file(&path, CHECKPOINT_MAGIC, self.key, |r, len| {
            let named: String = get_json(r, len)?;
            if named != stage.to_string() {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("holds the {named}, not the {stage}"),
                ));
            }
            parse(r, len)
        })
    }

    /// Saves the kNN graph stage.
    pub fn save_knn(&self, graph: &KnnGraph, report: &KnnReport) -> Result<(), CacheError> {
        self.write(Stage::KnnGraph, |w| {
            put_knn(w, graph)?;
            put_json(
                w,
                &KeptReport {
                    report: *report,
                    recall_bits: Some(report.recall.to_bits()),
                },
            )
        })
    }

    /// Loads the kNN graph stage, checked for `voxels` points with indices in range.
    pub fn load_knn(&self, voxels: usize) -> Result<(KnnGraph, KnnReport), CacheError> {
        self.load_knn_with(voxels, true)
    }

    /// [`Self::load_knn`], keeping the distances only with `distances` (the chain needs them,
    /// the finished hierarchy does not).
    fn load_knn_with(
        &self,
        voxels: usize,
        distances: bool,
    ) -> Result<(KnnGraph, KnnReport), CacheError> {
        let (graph, report) = self.read(Stage::KnnGraph, |r, len| {
            let graph = get_knn(r, len, distances)?;
            let kept: KeptReport = get_json(r, len)?;
            let mut report = kept.report;
            if let Some(bits) = kept.recall_bits {
                report.recall = f64::from_bits(bits);
            }
            Ok((graph, report))
        })?;
        check_knn(&graph, voxels, distances).map_err(|why| self.corrupt(Stage::KnnGraph, why))?;
        Ok((graph, report))
    }

    /// Saves the scale-0 chain and, in a file of its own, its calibration report.
    pub fn save_chain(&self, t0: &Csr, calibration: &CalibrationReport) -> Result<(), CacheError> {
        self.write(Stage::MarkovChain, |w| put_csr(w, t0))?;
        self.write(Stage::Calibration, |w| put_json(w, calibration))
    }

    /// Loads the scale-0 chain, checked to be `voxels` × `voxels`.
    pub fn load_chain(&self, voxels: usize) -> Result<Csr, CacheError> {
        let t0 = self.read(Stage::MarkovChain, get_csr)?;
        if t0.nrows() != voxels || t0.ncols != voxels {
            return Err(self.corrupt(Stage::MarkovChain, "not a chain over these voxels".into()));
        }
        Ok(t0)
    }

    /// Loads the calibration report of the scale-0 chain.
    pub fn load_calibration(&self) -> Result<CalibrationReport, CacheError> {
        self.read(Stage::Calibration, get_json)
    }

    /// Saves landmark level `scale` (1-based).
    pub fn save_level(&self, scale: usize, level: &LandmarkLevel) -> Result<(), CacheError> {
        self.write(Stage::Level(scale), |w| put_level(w, level))
    }

    /// Loads landmark level `scale` (1-based). Its consistency with the levels below is
    /// checked by the caller, which has them.
    pub fn load_level(&self, scale: usize) -> Result<LandmarkLevel, CacheError> {
        self.read(Stage::Level(scale), get_level)
    }

    /// Removes every checkpoint file of this key, landmark levels 1 to `levels` included;
    /// files already gone are no error.
    pub fn clear(&self, levels: usize) {
        let stages = [Stage::KnnGraph, Stage::MarkovChain, Stage::Calibration]
            .into_iter()
            .chain((1..=levels).map(Stage::Level));
        for stage in stages {
            let _ = std::fs::remove_file(self.path(stage));
        }
    }

    fn corrupt(&self, stage: Stage, why: String) -> CacheError {
        CacheError::Corrupt {
            path: self.path(stage),
            why,
        }
    }
}

/// Loads the longest sound prefix of the stages in `checkpoints`; a damaged or stale file is
/// noted and ends the prefix there.
fn resume(checkpoints: &Checkpoints, voxels: usize, progress: &dyn Progress) -> FinishedStages {
    let usable = |stage: Stage, e: CacheError| {
        if !matches!(e, CacheError::Missing(_)) {
            progress.note(&format!("warning: the {stage} checkpoint is unusable: {e}"));
        }
    };
    let mut found = FinishedStages::default();
    // The later stages are looked at first, the kNN graph last: with a chain or a level to
    // resume from, the graph is only checked and kept for the end, so its distances are not
    // read in beside the chain (4.3 GB each at the thesis size).
    let mut below = voxels;
    for scale in 1.. {
        let level = checkpoints.load_level(scale).and_then(|level| {
            check_level(&level, scale, below, voxels)
                .map_err(|why| checkpoints.corrupt(Stage::Level(scale), why))?;
            Ok(level)
        });
        match level {
            Ok(level) => {
                below = level.len();
                found.levels.push(level);
            }
            Err(e) => {
                usable(Stage::Level(scale), e);
                break;
            }
        }
    }
    if !found.levels.is_empty() {
        match checkpoints.load_calibration() {
            Ok(c) => found.chain = Some(FinishedChain::PastChain(c)),
            Err(e) => {
                usable(Stage::Calibration, e);
                found.levels.clear();
            }
        }
    }
    if found.chain.is_none() {
        let chain = checkpoints
            .load_chain(voxels)
            .and_then(|t0| Ok((t0, checkpoints.load_calibration()?)));
        match chain {
            Ok((t0, c)) => found.chain = Some(FinishedChain::Chain(t0, c)),
            Err(e) => usable(Stage::MarkovChain, e),
        }
    }
    match checkpoints.load_knn_with(voxels, found.chain.is_none()) {
        Ok(knn) => found.knn = Some(knn),
        Err(e) => {
            // Every later stage needs the graph before it.
            usable(Stage::KnnGraph, e);
            return FinishedStages::default();
        }
    }
    let mut names = vec![Stage::KnnGraph.to_string()];
    if found.chain.is_some() {
        names.push(Stage::MarkovChain.to_string());
    }
    names.extend((1..=found.levels.len()).map(|s| Stage::Level(s).to_string()));
    progress.note(&format!(
        "resuming the hierarchy build from its checkpoints: {}",
        names.join(", ")
    ));
    found
}

/// Tells `progress` whether `stage` was checkpointed (a failed save only costs the resume).
fn note_saved(progress: &dyn Progress, stage: Stage, result: Result<(), CacheError>) {
    match result {
        Ok(()) => progress.note(&format!("checkpoint: the {stage} is saved")),
        Err(e) => progress.note(&format!("warning: the {stage} was not checkpointed: {e}")),
    }
}

impl StageStore for Checkpoints {
    fn resume(&self, voxels: usize, progress: &dyn Progress) -> FinishedStages {
        if self.resume {
            resume(self, voxels, progress)
        } else {
            FinishedStages::default()
        }
    }

    fn keep_knn(&self, graph: &KnnGraph, report: &KnnReport, progress: &dyn Progress) -> bool {
        let saved = self.save_knn(graph, report);
        let kept = saved.is_ok();
        note_saved(progress, Stage::KnnGraph, saved);
        kept
    }

    fn knn_back(&self, voxels: usize, progress: &dyn Progress) -> Option<(KnnGraph, KnnReport)> {
        progress.stage(
            "kNN graph: read back from its checkpoint after the levels",
            0,
        );
        let back = self.load_knn_with(voxels, false);
        progress.finish();
        back.map_err(|e| progress.note(&format!("warning: the kNN graph checkpoint: {e}")))
            .ok()
    }

    fn keep_chain(&self, t0: &Csr, calibration: &CalibrationReport, progress: &dyn Progress) {
        note_saved(
            progress,
            Stage::MarkovChain,
            self.save_chain(t0, calibration),
        );
    }

    fn keep_level(&self, scale: usize, level: &LandmarkLevel, progress: &dyn Progress) {
        note_saved(progress, Stage::Level(scale), self.save_level(scale, level));
    }
}
