//! The rendering section, scale by scale: index construction (in [`super::index`]),
//! empty-TF frames at --image and at the thesis's size, and the labels-TF speed–accuracy
//! trade (in [`super::trade`]).

use super::cell_exact::CellExactRows;
use super::embeddings::Embeddings;
use super::index::{self, Backends, Index, Views};
use super::scene::{Level, Scene};
use super::trade::Trade;
use super::util::{opt, scale_name, time_frame};
use super::{thesis_frame_seconds, Chart, FlatArg, Plan, THESIS_HARDWARE};
use crate::dr::hierarchy::Hierarchy;
use crate::mapping::{LandmarkSet, PositionRule};
use crate::pipeline::backend::PreparedBackend;
use crate::render::{Frame, RenderSettings};
use crate::report::{chart, Table};
use crate::tf::{Rgba, TfRaster};
use crate::volume::Volume;
use anyhow::{Context, Result};

/// Index construction, empty-TF frames and the trade for every scale this run renders (none
/// without the section): its tables and charts.
// Scales index the hierarchy, its levels and the embeddings alike.
#[allow(clippy::needless_range_loop)]
pub(super) fn section(
    plan: &Plan,
    volume: &Volume,
    hierarchy: &Hierarchy,
    embeddings: &Embeddings,
    flat: bool,
) -> Result<(Vec<Table>, Vec<Chart>)> {
    if !plan.rendering {
        return Ok((Vec::new(), Vec::new()));
    }
    let mut out = Output::new(plan);
    let scene = Scene::new(plan, volume)?;
    for scale in (if flat { 0 } else { 1 })..=hierarchy.levels.len() {
        if plan
            .args
            .scales
            .as_ref()
            .is_some_and(|s| !s.contains(&scale))
        {
            continue;
        }
        let level = Level {
            scale,
            name: scale_name(scale),
            points: hierarchy.points(scale),
            original: if scale == 0 {
                (0..volume.voxel_count() as u32).collect()
            } else {
                hierarchy.levels[scale - 1].original_voxel.clone()
            },
            embedding: embeddings[scale].as_deref(),
        };
        render_scale(&scene, &mut out, hierarchy, &level)?;
    }
    out.finish(plan)
}

/// Index construction, empty-TF frames (at --image and the headline size) and the trade of
/// one scale.
fn render_scale(
    scene: &Scene,
    out: &mut Output,
    hierarchy: &Hierarchy,
    level: &Level,
) -> Result<()> {
    let (plan, volume) = (scene.plan, scene.volume);
    eprintln!(
        "bench: {}: index construction ({} points)",
        level.name, level.points
    );
    // `--flat graph` searches the flat baseline over the hierarchy's kNN graph instead.
    let set = if level.scale == 0 && plan.args.flat == FlatArg::Graph {
        None
    } else {
        Some(LandmarkSet::from_volume(volume, &level.original)?)
    };
    let mut hnsw = set.as_ref().map(|s| index::hnsw(scene, s)).transpose()?;
    let (maps_s, maps, maps_load) = match index::level_maps(scene, hierarchy, level)? {
        Some((s, m, load)) => (Some(s), Some(m), Some(load)),
        None => (None, None, None),
    };
    let lists = index::cell_lists(scene, level, maps.as_ref())?;
    out.index.push(
        level,
        hnsw.as_ref().map(|(s, _)| s),
        maps_s
            .as_ref()
            .zip(maps.as_ref())
            .zip(maps_load)
            .map(|((s, m), load)| (s, m, load)),
        lists
            .as_ref()
            .map(|(s, l)| (s, l.cell_lists().expect("built by the factory"))),
    );
    let views = Views::new(plan, volume, maps.as_ref())?;
    let backends = Backends::new(plan, &views, maps.as_ref(), lists.as_ref().map(|(_, l)| l))?;
    let positions = match (&maps, level.embedding) {
        (Some(m), Some(e)) => Some(m.positions(e, PositionRule::MaxInfluence)?),
        (None, Some(e)) => Some(e.to_vec()),
        _ => None,
    };
    let positions = positions.as_deref();

    // Empty TF: every configuration that can run, timed.
    let empty_colours = vec![[0.0f32; 4]; level.points];
    let mut hnsw = hnsw.as_mut().map(|(_, h)| h);
    let empty_raster = out.empty_frames(
        scene,
        level,
        &backends,
        hnsw.as_deref_mut(),
        &empty_colours,
        positions,
    )?;
    // The thesis's timing at its image size, for the backends cheap enough for it.
    out.headline_frames(
        scene,
        level,
        &backends,
        &empty_colours,
        positions.zip(empty_raster.as_ref()),
    )?;
    // The trade, with the labels TF.
    out.trade
        .measure(scene, level, &backends, hnsw, positions)?;
    if let (Some(cell_exact), Some(exact)) = (&views.cell_exact, &backends.exact) {
        out.cell_exact.measure(scene, level, cell_exact, &**exact)?;
    }
    Ok(())
}

/// The section's tables and chart data, filled scale by scale.
struct Output {
    index: Index,
    frames: Table,
    headline: Table,
    trade: Trade,
    cell_exact: CellExactRows,
    frame_bars: Vec<(String, f64)>,
    /// The backend whose bar stands for full-data mode in the chart on a scale without an
    /// HNSW index (`--flat graph`): the first approximate one.
    bar_backend: Option<String>,
}

impl Output {
    fn new(plan: &Plan) -> Self {
        Self {
            index: Index::new(plan),
            frames: frame_table(plan),
            headline: headline_table(plan),
            trade: Trade::new(plan),
            cell_exact: CellExactRows::new(plan),
            frame_bars: Vec::new(),
            bar_backend: None,
        }
    }

    /// Times the empty-TF frame of every configuration that can run; returns the empty
    /// raster of position mode (when there are positions).
    fn empty_frames(
        &mut self,
        scene: &Scene,
        level: &Level,
        backends: &Backends,
        hnsw: Option<&mut PreparedBackend>,
        empty_colours: &[Rgba],
        positions: Option<&[[f32; 2]]>,
    ) -> Result<Option<TfRaster>> {
        let settings = &scene.empty;
        if let Some(exact) = &backends.exact {
            if level.points <= scene.plan.args.exact_up_to {
                self.frame_row(scene, level, "full", "exact", &|| {
                    scene.full(&**exact, empty_colours, settings)
                })?;
            }
        }
        self.bar_backend = match hnsw {
            Some(_) => None,
            None => backends.approximate().first().map(|(l, _)| l.to_string()),
        };
        for (label, nn) in backends.approximate() {
            self.frame_row(scene, level, "full", label, &|| {
                scene.full(nn, empty_colours, settings)
            })?;
        }
        if let Some(hnsw) = hnsw {
            for &ef in &scene.plan.args.ef {
                hnsw.set_ef(ef);
                let backend = hnsw.nearest()?;
                self.frame_row(scene, level, "full", &format!("hnsw ef {ef}"), &|| {
                    scene.full(&*backend, empty_colours, settings)
                })?;
            }
        }
        let empty_raster = positions
            .map(|_| {
                TfRaster::from_tf(
                    &crate::tf::TransferFunction::default(),
                    crate::tf::Bounds::of_points(level.embedding.expect("positions need one"))
                        .context("the embedding has no extent")?,
                    64,
                    64,
                )
                .map_err(anyhow::Error::from)
            })
            .transpose()?;
        if let (Some(p), Some(r)) = (positions, &empty_raster) {
            self.frame_row(scene, level, "position", "—", &|| {
                scene.position(p, r, settings)
            })?;
        }
        Ok(empty_raster)
    }

    /// Times `f` and adds its row to the frame table (and a bar to the chart for position
    /// mode and hnsw at the first ef).
    fn frame_row(
        &mut self,
        scene: &Scene,
        level: &Level,
        mode: &str,
        backend: &str,
        f: &dyn Fn() -> Result<Frame>,
    ) -> Result<()> {
        let (plan, name) = (scene.plan, &level.name);
        let args = plan.args;
        eprintln!("bench: {name}: empty-TF frame, {mode} {backend}");
        let (s, samples, threads) = time_frame(plan.runs, args.repeat_below_seconds, f)?;
        self.frames.push(vec![
            name.clone(),
            level.points.to_string(),
            mode.into(),
            backend.into(),
            s.describe(3, ""),
            format!(
                "{:.0}",
                s.median * 1e9 * threads as f64 / samples.max(1) as f64
            ),
            if mode == "full" && backend == format!("hnsw ef {}", args.ef[0]) {
                opt(thesis_frame_seconds(level.scale), |s| format!("{s:.2}"))
            } else {
                "—".into()
            },
        ]);
        if mode == "full" && backend == format!("hnsw ef {}", args.ef[0]) || mode == "position" {
            self.frame_bars.push((format!("{name} {mode}"), s.median));
        } else if mode == "full" && self.bar_backend.as_deref() == Some(backend) {
            self.frame_bars
                .push((format!("{name} {mode} ({backend})"), s.median));
        }
        Ok(())
    }

    /// The empty-TF frames at the headline size (when there is one) with the fast backends
    /// and position mode (`position`: the positions and their empty raster).
    fn headline_frames(
        &mut self,
        scene: &Scene,
        level: &Level,
        backends: &Backends,
        empty_colours: &[Rgba],
        position: Option<(&[[f32; 2]], &TfRaster)>,
    ) -> Result<()> {
        let Some((hw, hh)) = scene.plan.headline else {
            return Ok(());
        };
        let big = RenderSettings {
            width: hw,
            height: hh,
            ..scene.empty
        };
        // cell-list and its descents, then cell at the first list length.
        for (label, nn) in backends.fast() {
            self.headline_row(scene, level, (hw, hh), "full", label, &|| {
                scene.full(nn, empty_colours, &big)
            })?;
        }
        if let Some((p, r)) = position {
            self.headline_row(scene, level, (hw, hh), "position", "—", &|| {
                scene.position(p, r, &big)
            })?;
        }
        Ok(())
    }

    /// Times `f`, a frame of `hw`×`hh` pixels, and adds its row to the headline table.
    fn headline_row(
        &mut self,
        scene: &Scene,
        level: &Level,
        (hw, hh): (u32, u32),
        mode: &str,
        backend: &str,
        f: &dyn Fn() -> Result<Frame>,
    ) -> Result<()> {
        let (plan, name) = (scene.plan, &level.name);
        eprintln!("bench: {name}: {hw}×{hh} empty-TF frame, {mode} {backend}");
        let (s, samples, threads) = time_frame(plan.runs, plan.args.repeat_below_seconds, f)?;
        self.headline.push(vec![
            name.clone(),
            level.points.to_string(),
            mode.into(),
            backend.into(),
            format!("{hw}×{hh}"),
            s.describe(3, ""),
            format!(
                "{:.0}",
                s.median * 1e9 * threads as f64 / samples.max(1) as f64
            ),
            samples.to_string(),
            if mode == "full" {
                opt(thesis_frame_seconds(level.scale), |s| {
                    format!("{s:.2} (hnsw)")
                })
            } else {
                "—".into()
            },
        ]);
        Ok(())
    }

    /// Writes the charts; the tables in report order and the charts.
    fn finish(self, plan: &Plan) -> Result<(Vec<Table>, Vec<Chart>)> {
        let args = plan.args;
        let (index_table, index_chart) = self.index.finish(plan)?;
        chart::bars(
            &args.out.join("frames.png"),
            &format!(
                "Frame time per scale (empty TF; full = hnsw ef {}, or the backend named)",
                args.ef[0]
            ),
            "seconds",
            &self.frame_bars,
        )?;
        let mut charts = vec![
            index_chart,
            ("frames.png".into(), "Frame time (log scale)".into()),
        ];
        let (trade_table, trade_chart) = self.trade.finish(plan)?;
        charts.extend(trade_chart);
        let mut tables = vec![index_table, self.frames];
        if plan.headline.is_some() {
            tables.push(self.headline);
        }
        tables.push(trade_table);
        tables.extend(self.cell_exact.finish());
        Ok((tables, charts))
    }
}

fn frame_table(plan: &Plan) -> Table {
    let (threads, (w, h)) = (plan.threads, plan.image);
    let mut frame_t = Table::new(
        "frames",
        "Frame time per scale, empty TF, no early ray termination (Fig 5.4 middle)",
        &[
            "scale",
            "points",
            "mode",
            "backend",
            "frame seconds",
            "ns per sample",
            THESIS_HARDWARE,
        ],
    );
    frame_t.note = format!(
        "CPU reference renderer on {threads} threads, {w}×{h} pixels, step {} voxels, camera at \
         azimuth 35°, elevation 25°; every sample pays for its lookup, as in the thesis's timing. \
         ns per sample: median frame seconds × the threads that rendered tiles (a frame of one \
         16×16 tile runs on one) ÷ samples. \
         The thesis rendered 512×512 (or its screen) on a GPU, so compare ratios between scales, \
         not absolute times.",
        plan.args.step
    );
    frame_t
}

fn headline_table(plan: &Plan) -> Table {
    let (threads, runs) = (plan.threads, plan.runs);
    let mut headline_t = Table::new(
        "headline",
        "The thesis's timing at its image size: empty TF, no early ray termination, fast backends",
        &[
            "scale",
            "points",
            "mode",
            "backend",
            "pixels",
            "frame seconds",
            "ns per sample",
            "samples",
            THESIS_HARDWARE,
        ],
    );
    headline_t.note = format!(
        "As the frame table, at the size the thesis timed (its figures: hnsw on a GPU, \
         512×512 or its screen), with the backends cheap enough for it on {threads} threads: \
         cell-list (alone and with its descent), cell at list {} and position mode. Sample \
         agreement of each backend: the trade table. Median (min–max, runs) of up to {runs} \
         runs.",
        plan.args.cell_beam[0]
    );
    headline_t
}
