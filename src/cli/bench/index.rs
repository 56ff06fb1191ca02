//! Index construction of the rendering section: the timed HNSW index, level maps and
//! per-cell candidate lists of a scale, the backends made from them, and the index table.

use super::scene::{Level, Scene};
use super::util::{opt, repeat, timed};
use super::{thesis_index_seconds, Chart, FlatArg, Plan, THESIS_HARDWARE};
use crate::cli::progress::Bars;
use crate::dr::hierarchy::Hierarchy;
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::{NoProgress, Progress};
use crate::mapping::cache::{load_chain, load_maps, save_chain, save_maps, MapParams};
use crate::mapping::{
    chain_levels, CellExactParams, CellListBackend, CellLists, CellParams, HnswParams, LandmarkSet,
    LevelMaps, NearestLandmark, DEFAULT_GRAPH_K,
};
use crate::pipeline::backend::{Backend, PreparedBackend};
use crate::report::{chart, Summary, Table};
use crate::volume::Volume;
use anyhow::Result;
use std::time::Instant;

/// The index table and the bars of its chart, filled scale by scale.
pub(super) struct Index {
    table: Table,
    bars: Vec<(String, f64)>,
}

impl Index {
    pub(super) fn new(plan: &Plan) -> Self {
        Self {
            table: index_table(plan),
            bars: Vec::new(),
        }
    }

    /// The row of `level` and its bars in the chart.
    pub(super) fn push(
        &mut self,
        level: &Level,
        hnsw: Option<&Summary>,
        maps: Option<(&Summary, &LevelMaps, MapLoads)>,
        lists: Option<(&Summary, &CellLists)>,
    ) {
        let name = &level.name;
        self.table.push(vec![
            name.clone(),
            level.points.to_string(),
            hnsw.map_or("— (not built: --flat graph)".into(), |s| {
                s.describe(3, "")
            }),
            maps.map_or(
                "— (the flat baseline has no landmark maps)".into(),
                |(s, _, _)| s.describe(3, ""),
            ),
            maps.map_or("—".into(), |(_, m, _)| {
                let t = m.seconds;
                format!("{:.1} / {:.1} / {:.1}", t.influence, t.graph, t.nearest)
            }),
            maps.map_or("—".into(), |(_, _, load)| {
                opt(load.cached, |s| format!("{s:.2}"))
            }),
            maps.map_or("—".into(), |(_, m, load)| {
                opt(load.positions, |s| {
                    format!("{s:.2} ({} voxels without a chain)", m.fallback_voxels)
                })
            }),
            maps.map_or("—".into(), |(_, m, _)| match &m.verification {
                None if level.scale == 0 => {
                    "every voxel its own landmark; graphs from the voxels' kNN graph".into()
                }
                None => "exact".into(),
                Some(v) => format!(
                    "graph: {:.4} / {} (landmark graph recall {:.3})",
                    v.voxel_agreement,
                    v.cell_agreement
                        .map_or("no cell centres".into(), |c| format!("{c:.4}")),
                    v.graph_recall
                ),
            }),
            lists.map_or("—".into(), |(s, l)| {
                format!("{} ({:.1})", s.describe(3, ""), l.mean_len())
            }),
            opt(thesis_index_seconds(level.scale), |s| format!("{s:.1}")),
        ]);
        if let Some(s) = hnsw {
            self.bars.push((format!("{name} HNSW"), s.median));
        }
        if let Some((s, _, _)) = maps {
            self.bars.push((format!("{name} cell maps"), s.median));
        }
        if let Some((s, _)) = lists {
            self.bars.push((format!("{name} cell lists"), s.median));
        }
    }

    /// Writes the chart; the table and the chart.
    pub(super) fn finish(self, plan: &Plan) -> Result<(Table, Chart)> {
        chart::bars(
            &plan.args.out.join("index.png"),
            "Index construction per scale",
            "seconds",
            &self.bars,
        )?;
        let index_chart = ("index.png".into(), "Index construction (log scale)".into());
        Ok((self.table, index_chart))
    }
}

/// The HNSW index over `set` (the points of a scale), timed.
pub(super) fn hnsw<'s>(
    scene: &Scene<'s>,
    set: &'s LandmarkSet,
) -> Result<(Summary, PreparedBackend<'s>)> {
    let (plan, volume) = (scene.plan, scene.volume);
    let hnsw_params = HnswParams {
        parallel_insert: true,
        ..HnswParams::default()
    };
    repeat(plan.runs, plan.args.repeat_below_seconds, || {
        timed(|| {
            let choice = Backend::Hnsw(hnsw_params);
            Ok(PreparedBackend::new(
                choice,
                set,
                None,
                volume,
                &NoProgress,
            )?)
        })
    })
}

/// What loading a level's maps takes once something is stored.
#[derive(Debug, Clone, Copy)]
pub(super) struct MapLoads {
    /// The full maps from their cache file (none for the flat baseline's, never cached).
    pub cached: Option<f64>,
    /// 2D-position mode's maps from the stored chain ([`LevelMaps::positions_only`]), as a
    /// level's first visit in that mode after `preprocess` builds them; none where there is
    /// no chain (the flat baseline) or too many voxels without one.
    pub positions: Option<f64>,
}

/// The level's maps for the cell backends, timed, and the seconds their cached copy and the
/// position scope from the stored chain (saved beside the report, then removed) take to load;
/// none for the flat baseline.
pub(super) fn level_maps(
    scene: &Scene,
    hierarchy: &Hierarchy,
    level: &Level,
) -> Result<Option<(Summary, LevelMaps, MapLoads)>> {
    let plan = scene.plan;
    if level.scale == 0 {
        if plan.args.flat != FlatArg::Graph {
            return Ok(None);
        }
        eprintln!("bench: {}: maps from the voxels' kNN graph", level.name);
        let (summary, maps) = repeat(plan.runs, plan.args.repeat_below_seconds, || {
            timed(|| {
                Ok(LevelMaps::flat(
                    scene.volume,
                    &hierarchy.knn,
                    DEFAULT_GRAPH_K,
                )?)
            })
        })?;
        let loads = MapLoads {
            cached: None,
            positions: None,
        };
        return Ok(Some((summary, maps, loads)));
    }
    let (summary, (maps, best)) = repeat(plan.runs, plan.args.repeat_below_seconds, || {
        timed(|| {
            // What LevelMaps::for_level_with does without a kept influence map (the trade
            // uses max-influence positions only), with the chain kept for the position scope.
            let clock = Instant::now();
            let best = chain_levels(
                scene.volume,
                &hierarchy.levels,
                level.scale,
                DEFAULT_THRESHOLD,
                &Bars::default(),
            )
            .pop()
            .expect("one per level");
            let maps = LevelMaps::from_chain(
                scene.volume,
                &hierarchy.levels,
                Some(&hierarchy.knn),
                level.scale,
                (best.clone(), clock.elapsed().as_secs_f64()),
                None,
                DEFAULT_GRAPH_K,
                &Bars::default(),
            )?;
            Ok((maps, best))
        })
    })?;
    let chain = plan
        .args
        .out
        .join(format!("chain-level{}.hsne", level.scale));
    save_chain(&best, level.scale, DEFAULT_THRESHOLD, 0, &chain)?;
    let clock = Instant::now();
    let stored = load_chain(
        scene.volume,
        level.points,
        (level.scale, DEFAULT_THRESHOLD),
        0,
        &chain,
    )?;
    let positions =
        LevelMaps::positions_only(scene.volume, &level.original, (stored, 0.0), &NoProgress)?;
    let positions_s = clock.elapsed().as_secs_f64();
    std::fs::remove_file(&chain)?;
    if let Some(p) = &positions {
        anyhow::ensure!(
            p.max_influence == maps.max_influence,
            "the position maps of {} differ from the full ones",
            level.name
        );
    }
    let params = MapParams {
        level: level.scale,
        threshold: DEFAULT_THRESHOLD,
        graph_k: DEFAULT_GRAPH_K,
    };
    let path = plan
        .args
        .out
        .join(format!("maps-level{}.hsne", level.scale));
    save_maps(&maps, &params, 0, &path)?;
    let clock = Instant::now();
    let loaded = load_maps(scene.volume, &level.original, &params, 0, &path);
    let cached_load_s = clock.elapsed().as_secs_f64();
    std::fs::remove_file(&path)?;
    anyhow::ensure!(
        loaded?.nearest == maps.nearest,
        "the cached maps of {} differ from the built ones",
        level.name
    );
    let loads = MapLoads {
        cached: Some(cached_load_s),
        // Too many voxels without a chain for brute force: position mode builds the full maps.
        positions: positions.is_some().then_some(positions_s),
    };
    Ok(Some((summary, maps, loads)))
}

/// The per-cell candidate lists over `maps`, timed; none without maps or --cell-list-beam.
pub(super) fn cell_lists<'m>(
    scene: &Scene<'m>,
    level: &Level,
    maps: Option<&'m LevelMaps>,
) -> Result<Option<(Summary, PreparedBackend<'m>)>> {
    let plan = scene.plan;
    let m = match maps {
        // Over every voxel of the flat baseline the lists would take longer than its frames.
        Some(m) if !plan.cell_list_beams.is_empty() && level.scale > 0 => m,
        _ => return Ok(None),
    };
    eprintln!("bench: {}: per-cell candidate lists", level.name);
    let lists = repeat(plan.runs, plan.args.repeat_below_seconds, || {
        timed(|| {
            let bars = WithoutNotes(Bars::default());
            Ok(PreparedBackend::new(
                Backend::CellList,
                &m.landmarks,
                Some(m),
                scene.volume,
                &bars,
            )?)
        })
    })?;
    Ok(Some(lists))
}

/// Progress bars without the factory's notes: the benchmark announces each build itself
/// (once, not once per timed run).
struct WithoutNotes(Bars);

impl Progress for WithoutNotes {
    fn stage(&self, name: &str, total: u64) {
        self.0.stage(name, total);
    }

    fn advance(&self, units: u64) {
        self.0.advance(units);
    }

    fn message(&self, text: &str) {
        self.0.message(text);
    }

    fn finish(&self) {
        self.0.finish();
    }
}

/// The factory's backends over a level's maps that build nothing beyond them (exact, cell at
/// each --cell-beam, and with --cell-exact the tree), held so that [`Backends`] can borrow
/// them.
pub(super) struct Views<'m> {
    exact: Option<PreparedBackend<'m>>,
    cells: Vec<(String, PreparedBackend<'m>)>,
    /// cell-exact with its (empty) per-cell sets, with --cell-exact.
    pub(super) cell_exact: Option<PreparedBackend<'m>>,
}

impl<'m> Views<'m> {
    pub(super) fn new(
        plan: &Plan,
        volume: &'m Volume,
        maps: Option<&'m LevelMaps>,
    ) -> Result<Self> {
        let Some(m) = maps else {
            return Ok(Self {
                exact: None,
                cells: Vec::new(),
                cell_exact: None,
            });
        };
        let view =
            |choice| PreparedBackend::new(choice, &m.landmarks, Some(m), volume, &NoProgress);
        let mut cells = plan
            .args
            .cell_beam
            .iter()
            .map(|&beam| {
                let params = CellParams {
                    beam,
                    ..CellParams::default()
                };
                Ok((format!("cell beam {beam}"), view(Backend::Cell(params))?))
            })
            .collect::<Result<Vec<_>>>()?;
        if plan.args.cell_exact {
            // The other backend that is exact by construction, timed in the same rows, searching
            // every sample as they do (its cell verdicts would settle every cell of an empty
            // TF at once; `render --nn tree` times them).
            let mut tree = view(Backend::Tree)?;
            tree.set_skip_empty(false);
            cells.push(("tree".to_string(), tree));
        }
        let cell_exact = plan
            .args
            .cell_exact
            .then(|| view(Backend::CellExact(CellExactParams::default())))
            .transpose()?;
        Ok(Self {
            exact: Some(view(Backend::Exact)?),
            cells,
            cell_exact,
        })
    }
}

/// The full-data backends of one scale but hnsw (whose ef is set per row).
pub(super) struct Backends<'b> {
    /// Brute force over the landmarks: the accuracy reference (levels only).
    pub(super) exact: Option<Box<dyn NearestLandmark + 'b>>,
    /// The cell backend at each --cell-beam.
    cells: Vec<(String, Box<dyn NearestLandmark + 'b>)>,
    /// cell-list and its descents, at each --cell-list-beam.
    lists: Vec<(String, Box<dyn NearestLandmark + 'b>)>,
}

impl<'b> Backends<'b> {
    pub(super) fn new(
        plan: &Plan,
        views: &'b Views<'b>,
        maps: Option<&'b LevelMaps>,
        lists: Option<&'b PreparedBackend<'b>>,
    ) -> Result<Self> {
        let exact = views.exact.as_ref().map(|v| v.nearest()).transpose()?;
        let cells = views
            .cells
            .iter()
            .map(|(label, v)| Ok((label.clone(), v.nearest()?)))
            .collect::<Result<Vec<_>>>()?;
        let lists = match (maps, lists) {
            (Some(m), Some(l)) => plan
                .cell_list_beams
                .iter()
                .map(|&beam| {
                    Ok(match beam {
                        0 => ("cell-list".to_string(), l.nearest()?),
                        // The factory's CellListDescent would build the lists again for
                        // every list length: the descents share the one timed build.
                        _ => {
                            let cell_lists = l.cell_lists().expect("built by the factory");
                            let descent = CellListBackend::new(&m.landmarks, cell_lists)?
                                .with_descent(&m.search_graph, beam)?;
                            (
                                format!("cell-list descent {beam}"),
                                Box::new(descent) as Box<dyn NearestLandmark>,
                            )
                        }
                    })
                })
                .collect::<Result<Vec<_>>>()?,
            _ => Vec::new(),
        };
        Ok(Self {
            exact,
            cells,
            lists,
        })
    }

    /// Every backend timed against exact but hnsw: cell at each list length (and the tree,
    /// with --cell-exact), then the cell lists.
    pub(super) fn approximate(&self) -> Vec<(&str, &dyn NearestLandmark)> {
        self.cells
            .iter()
            .chain(&self.lists)
            .map(|(l, c)| (l.as_str(), &**c as &dyn NearestLandmark))
            .collect()
    }

    /// The backends cheap enough for the thesis's image size: cell-list and its descents,
    /// then cell at the first list length.
    pub(super) fn fast(&self) -> Vec<(&str, &dyn NearestLandmark)> {
        self.lists
            .iter()
            .chain(self.cells.first())
            .map(|(l, c)| (l.as_str(), &**c as &dyn NearestLandmark))
            .collect()
    }
}

fn index_table(plan: &Plan) -> Table {
    let (threads, runs) = (plan.threads, plan.runs);
    let mut index_t = Table::new(
        "index",
        "Index construction per scale (Fig 5.4 left)",
        &[
            "scale",
            "points",
            "HNSW over the points (s)",
            "cell backend maps (s)",
            "maps stages (s): chain / graphs / nearest",
            "maps cached load (s)",
            "2D-position maps from the stored chain (s)",
            "maps search",
            "cell lists (s, mean landmarks per list)",
            THESIS_HARDWARE,
        ],
    );
    index_t.note = format!(
        "HNSW: USearch, M = 16, ef_construction = 200, parallel insert on {threads} threads, \
         as the thesis's ANN index. Cell backend maps: the nearest landmark of every voxel \
         and cell centre, the max-influence landmark and the landmark search graph: brute \
         force (exact) up to {pairs:.0e} voxel × landmark pairs or below {floor} landmarks, beyond \
         that the voxels' kNN lists where they hold enough landmarks, else an NN-descent graph \
         over the landmarks, and seeded graph searches, checked against brute force on {sample} \
         evenly spaced voxels and cell centres (agreement given as voxels / cell centres). \
         Stages of the last run: the influence chain, the landmark graphs, the nearest \
         landmarks of voxels and cell centres. Cached load: the maps saved to the maps cache's \
         file format and loaded back (the load alone is timed). 2D-position maps: the chain \
         saved as `preprocess` stores it, loaded back with the landmark rows, and the voxels \
         without a chain answered by brute force (what a level's first visit in 2D-position \
         mode costs after `preprocess`; — where they are too many for brute force). \
         Cell lists: the cell-list backend's candidates per trilinear cell, the nearest \
         landmarks of a 3×3×3 lattice over it (built on the maps). \
         Median (min–max, runs) of up to {runs} runs.",
        pairs = crate::mapping::EXACT_MAP_PAIRS,
        floor = crate::mapping::GRAPH_FROM_LANDMARKS,
        sample = crate::mapping::MAP_VERIFY_SAMPLE,
    );
    index_t
}
