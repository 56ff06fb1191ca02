//! The hierarchy section: the benchmark's own build, timed stage by stage with its peak
//! memory (or loaded from the cache with --reuse-hierarchy), and its table.

use super::util::{gib, secs};
use super::Plan;
use crate::cli::progress::Bars;
use crate::dr::cache;
use crate::dr::checkpoint::Checkpoints;
use crate::dr::hierarchy::{build_hierarchy_with, BuildSeconds, Hierarchy, HierarchyParams};
use crate::dr::Progress;
use crate::pipeline::hierarchy::hierarchy_key;
use crate::pipeline::Loaded;
use crate::report::{memory, Table};
use crate::volume::Volume;
use anyhow::{Context, Result};
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

/// One stage of a hierarchy build as the progress callbacks saw it.
#[derive(Debug, Clone)]
struct StageRecord {
    name: String,
    seconds: f64,
    peak: Option<u64>,
}

/// Progress that draws the usual bars and also records each stage's wall time and peak
/// resident memory (the peak is reset when a stage starts).
struct StageLog {
    bars: Bars,
    clock: Instant,
    stages: Mutex<Vec<(StageRecord, f64)>>,
}

impl StageLog {
    fn new() -> Self {
        Self {
            bars: Bars::default(),
            clock: Instant::now(),
            stages: Mutex::new(Vec::new()),
        }
    }

    fn close(&self, stages: &mut [(StageRecord, f64)]) {
        if let Some((rec, start)) = stages.last_mut() {
            if rec.peak.is_none() {
                rec.seconds = self.clock.elapsed().as_secs_f64() - *start;
                rec.peak = memory::heap_peak_bytes().or_else(memory::peak_bytes);
                // A line per stage as it ends, so a long run's log shows where time and
                // memory went even if the run does not finish.
                eprintln!(
                    "bench:   {}: {:.1} s, peak {} GiB",
                    rec.name,
                    rec.seconds,
                    gib(rec.peak)
                );
            }
        }
    }

    /// The stages, the last one closed now.
    fn records(&self) -> Vec<StageRecord> {
        let mut stages = self.stages.lock().expect("stage log");
        self.close(&mut stages);
        stages.iter().map(|(r, _)| r.clone()).collect()
    }
}

impl Progress for StageLog {
    fn stage(&self, name: &str, total: u64) {
        let mut stages = self.stages.lock().expect("stage log");
        self.close(&mut stages);
        memory::reset_heap_peak();
        memory::reset_peak();
        stages.push((
            StageRecord {
                name: name.to_string(),
                seconds: 0.0,
                peak: None,
            },
            self.clock.elapsed().as_secs_f64(),
        ));
        drop(stages);
        self.bars.stage(name, total);
    }

    fn advance(&self, units: u64) {
        self.bars.advance(units);
    }

    fn message(&self, text: &str) {
        self.bars.message(text);
    }

    fn finish(&self) {
        self.bars.finish();
    }
}

/// Stage groups of a build, in pipeline order.
pub(super) const GROUPS: [&str; 4] = [
    "kNN graph",
    "Markov chain",
    "landmark walks",
    "influence walks + next transition matrix",
];

fn group_of(stage: &str) -> usize {
    if stage.starts_with("kNN") {
        0
    } else if stage.contains("Markov") {
        1
    } else if stage.contains("landmark walks") {
        2
    } else {
        3
    }
}

/// A timed hierarchy build: seconds and peak memory per stage group.
pub(super) struct TimedBuild {
    pub(super) voxels: usize,
    /// The hierarchy (taken by the benchmark's own build; dropped for the scaling builds).
    pub(super) hierarchy: Option<Hierarchy>,
    pub(super) recall: f64,
    seconds: BuildSeconds,
    pub(super) group_seconds: [f64; 4],
    group_peak: [Option<u64>; 4],
    /// Heap (or resident) bytes when the build started: the volume and what came before.
    start_resident: Option<u64>,
    pub(super) total_seconds: f64,
}

impl TimedBuild {
    /// The build's own peak: the highest stage peak above the resident size at its start.
    pub(super) fn peak_above_start(&self) -> Option<u64> {
        let peak = self.group_peak.iter().flatten().copied().max()?;
        Some(peak.saturating_sub(self.start_resident?))
    }
}

/// A fresh build of `volume`'s hierarchy as `preprocess` makes it: its stages checkpointed
/// (in a folder of their own under `scratch`, removed afterwards), which lets the build hold
/// less while the levels are made.
pub(super) fn timed_build(
    volume: &Volume,
    params: &HierarchyParams,
    scratch: &Path,
) -> Result<TimedBuild> {
    let dir = scratch.join(format!("bench-checkpoints-{}", std::process::id()));
    let checkpoints = Checkpoints::new(&dir, hierarchy_key(volume, params), false);
    let start_resident = memory::heap_bytes().or_else(memory::resident_bytes);
    let log = StageLog::new();
    let clock = Instant::now();
    let built = build_hierarchy_with(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(volume.dims()),
        params,
        &checkpoints,
        &log,
    );
    let total_seconds = clock.elapsed().as_secs_f64();
    checkpoints.clear(params.hsne.scales);
    let _ = std::fs::remove_dir(&dir);
    let (hierarchy, seconds) = built.context("building the HSNE hierarchy")?;
    let mut group_peak: [Option<u64>; 4] = [None; 4];
    for r in log.records() {
        let g = group_of(&r.name);
        group_peak[g] = match (group_peak[g], r.peak) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
    let levels = &seconds.levels;
    let group_seconds = [
        seconds.knn,
        seconds.markov_chain,
        levels.iter().map(|l| l.landmark_walks).sum(),
        levels
            .iter()
            .map(|l| l.influence_walks + l.transition)
            .sum(),
    ];
    Ok(TimedBuild {
        voxels: volume.voxel_count(),
        recall: hierarchy.knn_report.recall,
        hierarchy: Some(hierarchy),
        seconds,
        group_seconds,
        group_peak,
        start_resident,
        total_seconds,
    })
}

/// The benchmark's hierarchy, built fresh and timed (or loaded with --reuse-hierarchy), its
/// timed build when there was one, and the hierarchy table.
pub(super) fn section(plan: &Plan, volume: &Volume) -> Result<(Loaded, Option<TimedBuild>, Table)> {
    let key = hierarchy_key(volume, &plan.params);
    let store = plan.args.hierarchy.store();
    let path = store.hierarchy_path(key);
    let (hierarchy, main_build) = build_or_load(plan, volume, key, &path)?;
    let table = table(
        plan,
        volume.voxel_count(),
        &hierarchy,
        main_build.as_ref(),
        &path,
    );
    let loaded = Loaded::new(
        hierarchy,
        key,
        &store,
        main_build.as_ref().map(|b| b.seconds.clone()),
        main_build.as_ref().map_or(0.0, |b| b.total_seconds),
    );
    Ok((loaded, main_build, table))
}

/// The cached hierarchy at `path` with --reuse-hierarchy when it is usable, else a timed
/// build (saved to `path`).
fn build_or_load(
    plan: &Plan,
    volume: &Volume,
    key: u64,
    path: &Path,
) -> Result<(Hierarchy, Option<TimedBuild>)> {
    let voxels = volume.voxel_count();
    let reused = if plan.args.reuse_hierarchy && path.exists() {
        eprintln!("bench: loading the hierarchy from {}", path.display());
        match cache::load(path, key) {
            Ok(h) => Some(h),
            Err(e) => {
                eprintln!("bench: the cached hierarchy is not usable ({e}); building it");
                None
            }
        }
    } else {
        None
    };
    Ok(match reused {
        Some(h) => (h, None),
        None => {
            eprintln!("bench: building the hierarchy of {voxels} voxels");
            let mut build = timed_build(volume, &plan.params, &plan.args.hierarchy.store().dir)?;
            let h = build
                .hierarchy
                .take()
                .expect("a fresh build has its hierarchy");
            cache::save(&h, key, path).context("saving the hierarchy")?;
            (h, Some(build))
        }
    })
}

/// The "hierarchy" table: seconds and peak memory per stage of `main_build` (none when the
/// hierarchy was loaded from `path`).
fn table(
    plan: &Plan,
    voxels: usize,
    hierarchy: &Hierarchy,
    main_build: Option<&TimedBuild>,
    path: &Path,
) -> Table {
    let args = plan.args;
    let mut t = Table::new(
        "hierarchy",
        "Hierarchy build: seconds and peak memory per stage",
        &["stage", "seconds", "peak memory (GiB)"],
    );
    t.note = format!(
        "{voxels} voxels × {} attributes, k = {}, {} landmark levels, seed {}; one build \
         (a build is deterministic, its time varies little). kNN recall {:.3} on {} sampled \
         voxels{}. Peak memory is the peak of live heap bytes during the stage (counted by the \
         binary's allocator; the resident peak where it is not installed), so it includes \
         the volume itself.",
        args.channels,
        hierarchy.knn_report.k,
        hierarchy.levels.len(),
        args.seed,
        hierarchy.knn_report.recall,
        hierarchy.knn_report.recall_sample,
        if hierarchy.knn_report.exact {
            " (exact graph)"
        } else {
            ""
        }
    );
    if let Some(main_build) = main_build {
        let ks = &main_build.seconds.knn_stages;
        for (i, g) in GROUPS.iter().enumerate() {
            t.push(vec![
                g.to_string(),
                secs(main_build.group_seconds[i]),
                gib(main_build.group_peak[i]),
            ]);
            if i == 0 {
                for (name, s) in [
                    ("  kNN: index / tree order and leaves", ks.insert),
                    ("  kNN: search / descent rounds", ks.search),
                    ("  kNN: recall check", ks.recall),
                ] {
                    if s > 0.0 {
                        t.push(vec![name.into(), secs(s), String::new()]);
                    }
                }
            }
        }
        for (i, l) in main_build.seconds.levels.iter().enumerate() {
            t.push(vec![
                format!("  level {}: walks / influence / transition", i + 1),
                format!(
                    "{} / {} / {}",
                    secs(l.landmark_walks),
                    secs(l.influence_walks),
                    secs(l.transition)
                ),
                String::new(),
            ]);
        }
        t.push(vec![
            "total".into(),
            secs(main_build.total_seconds),
            gib(main_build.group_peak.iter().flatten().copied().max()),
        ]);
    } else {
        t.note.push_str(&format!(
            " This run loaded the hierarchy from {} (--reuse-hierarchy): its build was not \
             timed here.",
            path.display()
        ));
    }
    if let Some(reason) = &hierarchy.stopped {
        t.note
            .push_str(&format!(" The hierarchy stopped early: {reason}."));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_groups_follow_the_core_stage_names() {
        assert_eq!(group_of("kNN graph: descent round 3"), 0);
        assert_eq!(group_of("kNN recall (exact search on a sample)"), 0);
        assert_eq!(group_of("scale 0: Markov chain"), 1);
        assert_eq!(group_of("level 2: landmark walks"), 2);
        assert_eq!(group_of("level 2: influence walks"), 3);
    }
}
