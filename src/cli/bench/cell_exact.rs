//! The cell-exact rows of the rendering section (`--cell-exact`): its empty-TF frame while it
//! builds its sets and once they are built, a labels-TF frame with empty-space skipping, its
//! agreement with exact under the labels and the random TF, and its sets (length, build cost,
//! and the cost of a TF edit to the skipping verdicts).

use super::scene::{Level, Scene};
use super::util::{opt, time_frame, timed};
use super::Plan;
use crate::mapping::NearestLandmark;
use crate::pipeline::backend::PreparedBackend;
use crate::render::metrics::{differing_pixel_share, sample_agreement};
use crate::render::{Frame, RenderSettings};
use crate::report::Table;
use crate::tf::labels::LabelTf;
use crate::tf::Rgba;
use anyhow::{Context, Result};

/// The cell-exact tables, filled scale by scale.
pub(super) struct CellExactRows {
    frames: Table,
    sets: Table,
}

impl CellExactRows {
    pub(super) fn new(plan: &Plan) -> Self {
        let ((w, h), (tw, th)) = (plan.image, plan.trade_image);
        let mut frames = Table::new(
            "cell_exact_frames",
            "cell-exact frames (exact by construction)",
            &[
                "scale",
                "landmarks",
                "frame",
                "pixels",
                "seconds",
                "ns of CPU per sample",
                "samples",
                "sample agreement vs exact",
                "pixels differing from exact",
            ],
        );
        frames.note = format!(
            "Empty TF: no early termination and no skipping (the TF shows nothing, so skipping \
             would pass every cell), {w}×{h}; the first frame builds the sets of every cell its \
             rays reach, the second reuses them. Labels and random TF: early termination, \
             {tw}×{th}, after the empty-TF frames (their sets kept); 'skipping' is timed \
             without recording samples, the agreement rows record them (and so do not skip). \
             Exact is brute force over the level's landmarks. ns of CPU per sample counts the \
             threads that rendered the frame."
        );
        let mut sets = Table::new(
            "cell_exact_sets",
            "cell-exact candidate sets after the frames above",
            &[
                "scale",
                "landmarks",
                "sets built",
                "mean length",
                "p99 length",
                "max length",
                "mean share of the level",
                "set build CPU s",
                "CPU ms per set",
                "TF edit: skip verdicts of every built set (ms)",
                "sets showing under the labels TF",
            ],
        );
        sets.note = "Sets are built the first time a ray reaches their cell and kept for the \
                     level. The TF edit row recomputes, for the labels TF, whether each built \
                     set holds a visible landmark: the skipping verdicts a TF edit changes \
                     (the renderer itself decides a cell's verdict when a ray first reaches \
                     it in a frame)."
            .into();
        Self { frames, sets }
    }

    /// Measures cell-exact (`prepared`, whose sets persist across these frames) at `level`
    /// against `exact`.
    pub(super) fn measure(
        &mut self,
        scene: &Scene,
        level: &Level,
        prepared: &PreparedBackend,
        exact: &dyn NearestLandmark,
    ) -> Result<()> {
        let (plan, name) = (scene.plan, &level.name);
        let plain = prepared.nearest_with_skipping(false)?;
        let skipping = prepared.nearest_with_skipping(true)?;
        let empty = vec![[0.0f32; 4]; level.points];
        let (w, h) = plan.image;
        let (tw, th) = plan.trade_image;
        eprintln!("bench: {name}: cell-exact, empty-TF frame (builds the sets)");
        let (s, frame) = timed(|| scene.full(&*plain, &empty, &scene.empty))?;
        self.frame_row(level, "empty TF, first frame", (w, h), s, &frame, None);
        eprintln!("bench: {name}: cell-exact, empty-TF frame (sets built)");
        let (s, samples, threads) = time_frame(plan.runs, plan.args.repeat_below_seconds, &|| {
            scene.full(&*plain, &empty, &scene.empty)
        })?;
        self.frames.push(vec![
            name.clone(),
            level.points.to_string(),
            "empty TF, sets built".into(),
            format!("{w}×{h}"),
            s.describe(3, ""),
            ns_per_sample(s.median, threads, samples),
            samples.to_string(),
            "—".into(),
            "—".into(),
        ]);
        let labels = LabelTf::phantom().landmark_colours(scene.labels, &level.original)?;
        let random = crate::tf::random_landmark_colours(level.points, crate::tf::RANDOM_TF_SEED);
        eprintln!("bench: {name}: cell-exact, labels-TF frame with skipping");
        let (s, frame) = timed(|| scene.full(&*skipping, &labels, &scene.tf))?;
        self.frame_row(level, "labels TF, skipping", (tw, th), s, &frame, None);
        let record = RenderSettings {
            record_samples: true,
            ..scene.tf
        };
        for (tf, colours) in [("labels", &labels), ("random", &random)] {
            eprintln!("bench: {name}: cell-exact against exact, {tf} TF");
            let reference = scene.full(exact, colours, &record)?;
            let (s, frame) = timed(|| scene.full(&*plain, colours, &record))?;
            self.frame_row(
                level,
                &format!("{tf} TF, recorded"),
                (tw, th),
                s,
                &frame,
                Some(&reference),
            );
        }
        self.sets_row(scene, level, prepared, &labels)
    }

    /// A frame's row; `reference` gives its agreement with exact.
    fn frame_row(
        &mut self,
        level: &Level,
        what: &str,
        (w, h): (u32, u32),
        seconds: f64,
        frame: &Frame,
        reference: Option<&Frame>,
    ) {
        let agreement = reference.and_then(|r| {
            let (a, b) = (r.samples.as_ref()?, frame.samples.as_ref()?);
            sample_agreement(a, b).ok().map(|x| x.share())
        });
        let differ = reference.and_then(|r| differing_pixel_share(&r.image, &frame.image, 0).ok());
        self.frames.push(vec![
            level.name.clone(),
            level.points.to_string(),
            what.into(),
            format!("{w}×{h}"),
            format!("{seconds:.3}"),
            ns_per_sample(seconds, frame.stats.threads, frame.stats.samples),
            frame.stats.samples.to_string(),
            opt(agreement, |a| format!("{a:.4}")),
            opt(differ, |d| format!("{d:.4}")),
        ]);
    }

    /// The sets' row: their lengths, build cost and the TF edit's cost under `labels`.
    fn sets_row(
        &mut self,
        scene: &Scene,
        level: &Level,
        prepared: &PreparedBackend,
        labels: &[Rgba],
    ) -> Result<()> {
        let sets = prepared
            .cell_exact_sets()
            .context("a cell-exact backend has sets")?;
        let st = sets.length_stats();
        // The renderer's own rule for a landmark that shows (its corrected colour is not 0).
        let step = scene.tf.step;
        let visible: Vec<bool> = labels
            .iter()
            .map(|&c| crate::render::settings::corrected(c, step) != [0.0; 4])
            .collect();
        let (edit_s, showing) = timed(|| Ok(sets.showing(&visible)))?;
        self.sets.push(vec![
            level.name.clone(),
            level.points.to_string(),
            st.built.to_string(),
            format!("{:.1}", st.mean),
            st.p99.to_string(),
            st.max.to_string(),
            format!("{:.3}", st.mean / level.points.max(1) as f64),
            format!("{:.2}", st.build_cpu_seconds),
            format!("{:.2}", 1e3 * st.build_cpu_seconds / st.built.max(1) as f64),
            format!("{:.1}", edit_s * 1e3),
            format!("{showing} of {}", st.built),
        ]);
        Ok(())
    }

    /// The tables (none when no scale measured cell-exact).
    pub(super) fn finish(self) -> Vec<Table> {
        if self.sets.rows.is_empty() {
            return Vec::new();
        }
        vec![self.frames, self.sets]
    }
}

fn ns_per_sample(seconds: f64, threads: usize, samples: u64) -> String {
    format!(
        "{:.0}",
        seconds * 1e9 * threads as f64 / samples.max(1) as f64
    )
}
