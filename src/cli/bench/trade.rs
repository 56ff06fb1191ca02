//! The speed–accuracy trade of the rendering section: labels-TF frames of every backend of a
//! scale against its exact reference and the ground truth, and their chart.

use super::index::Backends;
use super::scene::{Level, Scene};
use super::util::{db, opt, repeat};
use super::{Chart, Plan};
use crate::mapping::NearestLandmark;
use crate::pipeline::backend::PreparedBackend;
use crate::render::metrics::{differing_pixel_share, psnr, sample_agreement};
use crate::render::{Frame, RenderSettings};
use crate::report::chart::{self, TradePoint};
use crate::report::{Summary, Table};
use crate::tf::labels::LabelTf;
use crate::tf::Rgba;
use anyhow::Result;

/// One rendered configuration of a level.
struct Config<'a> {
    mode: &'static str,
    backend: String,
    nn: Option<&'a dyn NearestLandmark>,
}

/// A labels-TF frame of one configuration: mode, backend, its time and the frame.
type Row = (&'static str, String, Summary, Frame);

/// The exact reference frame of a level and its time.
type Reference = (Summary, Frame);

/// The trade table and the points of its chart, filled scale by scale.
pub(super) struct Trade {
    table: Table,
    points: Vec<TradePoint>,
}

impl Trade {
    pub(super) fn new(plan: &Plan) -> Self {
        let (tw, th) = plan.trade_image;
        let mut trade_t = Table::new(
            "trade",
            "Speed–accuracy trade, labels TF",
            &[
                "scale",
                "mode",
                "backend",
                "frame seconds",
                "speed-up vs exact",
                "sample agreement vs exact",
                "PSNR vs exact (dB)",
                "PSNR vs ground truth (dB)",
                "pixels differing from exact",
            ],
        );
        trade_t.note = format!(
            "The labels TF (one colour per ground-truth class of each landmark's own voxel), \
             early ray termination at {}; {tw}×{th} pixels. Exact is the full-data reference of its \
             level (brute force over the landmarks); ground truth colours every sample by the true \
             label of its nearest voxel. Sample agreement: share of samples given the same \
             landmark as exact.",
            crate::render::cpu::DEFAULT_EARLY_TERMINATION
        );
        Self {
            table: trade_t,
            points: Vec::new(),
        }
    }

    /// Renders `level` with the labels TF by every backend (and position mode, given
    /// `positions`) and adds their rows and chart points.
    pub(super) fn measure(
        &mut self,
        scene: &Scene,
        level: &Level,
        backends: &Backends,
        hnsw: Option<&mut PreparedBackend>,
        positions: Option<&[[f32; 2]]>,
    ) -> Result<()> {
        let colours = LabelTf::phantom().landmark_colours(scene.labels, &level.original)?;
        let (reference, rows) = frames(scene, level, backends, hnsw, positions, &colours)?;
        self.push_rows(scene, level, reference.as_ref(), rows)
    }

    /// Compares each of `rows` with the exact `reference` and the ground truth.
    fn push_rows(
        &mut self,
        scene: &Scene,
        level: &Level,
        reference: Option<&Reference>,
        rows: Vec<Row>,
    ) -> Result<()> {
        let name = &level.name;
        let exact_median = reference.map(|(s, _)| s.median);
        for (mode, backend, s, f) in rows {
            let vs_exact = reference.map(|(_, r)| r);
            let agreement = match (vs_exact.and_then(|r| r.samples.as_ref()), &f.samples) {
                (Some(a), Some(b)) if mode == "full" => Some(sample_agreement(a, b)?.share()),
                _ => None,
            };
            let p_exact = vs_exact.map(|r| psnr(&r.image, &f.image)).transpose()?;
            let differ = vs_exact
                .map(|r| differing_pixel_share(&r.image, &f.image, 0))
                .transpose()?;
            let p_truth = psnr(&scene.truth.image, &f.image)?;
            self.table.push(vec![
                name.clone(),
                mode.into(),
                backend.clone(),
                s.describe(3, ""),
                opt(exact_median, |e| format!("{:.1}×", e / s.median)),
                opt(agreement, |a| format!("{:.4}", a)),
                opt(p_exact, db),
                db(p_truth),
                opt(differ, |d| format!("{:.4}", d)),
            ]);
            if let Some(p) = p_exact {
                self.points.push(TradePoint {
                    label: format!("{name} {}", if mode == "full" { &backend } else { mode }),
                    series: if mode == "full" {
                        backend.split_whitespace().next().unwrap_or("").to_string()
                    } else {
                        "position".into()
                    },
                    seconds: s.median,
                    psnr_db: p,
                });
            }
        }
        Ok(())
    }

    /// Writes the trade chart when there is a point to plot; the table and the chart.
    pub(super) fn finish(self, plan: &Plan) -> Result<(Table, Option<Chart>)> {
        // Only the levels have an exact reference: a run of the flat baseline alone has no
        // point to plot.
        if self.points.is_empty() {
            return Ok((self.table, None));
        }
        chart::trade_scatter(
            &plan.args.out.join("trade.png"),
            "Speed–accuracy trade (labels TF)",
            &self.points,
        )?;
        let trade_chart = (
            "trade.png".into(),
            "Frame time vs PSNR against exact, Pareto front in black".into(),
        );
        Ok((self.table, Some(trade_chart)))
    }
}

/// The labels-TF frames of `level`: the exact reference (levels only) and every row, the
/// reference first.
fn frames(
    scene: &Scene,
    level: &Level,
    backends: &Backends,
    hnsw: Option<&mut PreparedBackend>,
    positions: Option<&[[f32; 2]]>,
    colours: &[Rgba],
) -> Result<(Option<Reference>, Vec<Row>)> {
    let (plan, name) = (scene.plan, &level.name);
    let (runs, below) = (plan.runs, plan.args.repeat_below_seconds);
    let record = RenderSettings {
        record_samples: true,
        clip: None,
        ..scene.tf
    };
    let reference = match &backends.exact {
        Some(exact) => {
            eprintln!("bench: {name}: exact reference frame");
            let (s, frame) = repeat(
                if level.points <= plan.args.exact_up_to {
                    runs
                } else {
                    1
                },
                below,
                || {
                    let f = scene.full(&**exact, colours, &record)?;
                    Ok((f.stats.wall_seconds, f))
                },
            )?;
            Some((s, frame))
        }
        None => None,
    };
    let mut configs: Vec<Config> = Vec::new();
    for (label, nn) in backends.approximate() {
        configs.push(Config {
            mode: "full",
            backend: label.to_string(),
            nn: Some(nn),
        });
    }
    let mut hnsw_rows = Vec::new();
    if let Some(hnsw) = hnsw {
        for &ef in &plan.args.ef {
            hnsw.set_ef(ef);
            eprintln!("bench: {name}: labels-TF frame, full hnsw ef {ef}");
            let backend = hnsw.nearest()?;
            let (s, f) = repeat(runs, below, || {
                let f = scene.full(&*backend, colours, &record)?;
                Ok((f.stats.wall_seconds, f))
            })?;
            hnsw_rows.push((format!("hnsw ef {ef}"), s, f));
        }
    }
    let mut rows: Vec<Row> = Vec::new();
    for c in &configs {
        eprintln!("bench: {name}: labels-TF frame, {} {}", c.mode, c.backend);
        let nn = c.nn.expect("full-data configs have a backend");
        let (s, f) = repeat(runs, below, || {
            let f = scene.full(nn, colours, &record)?;
            Ok((f.stats.wall_seconds, f))
        })?;
        rows.push((c.mode, c.backend.clone(), s, f));
    }
    for (b, s, f) in hnsw_rows {
        rows.push(("full", b, s, f));
    }
    if let (Some(p), Some(e)) = (positions, level.embedding) {
        eprintln!("bench: {name}: labels-TF frame, position");
        let raster = LabelTf::raster(e, colours, crate::tf::raster::DEFAULT_RESOLUTION)?;
        let (s, f) = repeat(runs, below, || {
            let f = scene.position(p, &raster, &scene.tf)?;
            Ok((f.stats.wall_seconds, f))
        })?;
        rows.push(("position", "—".into(), s, f));
    }
    if let Some((s, f)) = &reference {
        rows.insert(0, ("full", "exact".into(), *s, f.clone()));
    }
    Ok((reference, rows))
}
