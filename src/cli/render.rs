//! `hsne-volume render`: one frame of the CPU reference renderer, with its timings and, on
//! request, its agreement with the exact backend and with the ground truth.

use super::preprocess::{load_or_embed, EmbeddingArgs, HierarchyArgs};
use super::progress::Bars;
use super::DataArgs;
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::mapping::{
    CellExactParams, CellExactSets, CellLists, CellParams, HnswParams, LandmarkSet, LevelMaps,
    NearestLandmark, PositionRule, DEFAULT_GRAPH_K,
};
use crate::pipeline::backend::parse_beam;
use crate::pipeline::{Backend, DefaultColours, PreparedBackend};
use crate::render::metrics::{differing_pixel_share, ground_truth, psnr, sample_agreement};
use crate::render::{render, Camera, Frame, Mode, RenderSettings};
use crate::tf::labels::LabelTf;
use crate::tf::preset::Preset;
use crate::tf::{Bounds, RasterFilter, Rgba, TfRaster, TransferFunction};
use crate::volume::Volume;
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;

/// `--mode` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModeArg {
    /// Interpolate all attributes, find the sample's landmark, take its TF colour.
    Full,
    /// Interpolate the voxels' precomputed 2D positions, look the TF raster up.
    Position,
}

/// `--nn` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NnArg {
    /// Brute force over all landmarks (the accuracy reference).
    Exact,
    /// An HNSW index over the landmarks (the thesis's method; USearch, M 16, ef_construction
    /// 200, --ef).
    Hnsw,
    /// The 8 corner voxels' nearest landmarks, then a search on the landmark graph.
    Cell,
    /// A precomputed candidate list per cell (nearest landmarks of a 3×3×3 lattice over the
    /// cell); a sample measures only its cell's list. Costs a per-level build.
    CellList,
    /// `cell-list`, then a best-first search on the cell backend's landmark graph seeded
    /// with the whole list, keeping `--cell-beam` entries (greedy only at `--cell-beam 1`).
    CellListDescent,
    /// Per cell a candidate set that provably holds the exact nearest landmark of every
    /// sample in it (built the first time a ray reaches the cell): exact answers, scanning
    /// only the set.
    CellExact,
    /// An exact search over a ball tree of the landmarks: the exact backend's answers,
    /// passing over the parts of the tree too far from the sample.
    Tree,
}

impl NnArg {
    /// The pipeline's backend choice, with the options that apply to it.
    pub fn backend(self, ef: usize, cell_beam: usize, cell_shortcut: bool) -> Backend {
        match self {
            NnArg::Exact => Backend::Exact,
            NnArg::Hnsw => Backend::Hnsw(HnswParams {
                ef,
                ..HnswParams::default()
            }),
            NnArg::Cell => Backend::Cell(CellParams {
                uniform_shortcut: cell_shortcut,
                beam: cell_beam,
                ..CellParams::default()
            }),
            NnArg::CellList => Backend::CellList,
            NnArg::CellListDescent => Backend::CellListDescent { beam: cell_beam },
            NnArg::CellExact => Backend::CellExact(CellExactParams::default()),
            NnArg::Tree => Backend::Tree,
        }
    }
}

/// `--position-rule` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PositionRuleArg {
    /// Each voxel at its max-influence landmark's position (the thesis's renderer).
    MaxInfluence,
    /// Each voxel at the influence-weighted average of its landmarks' positions.
    Weighted,
}

/// Arguments of `render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    hierarchy: HierarchyArgs,
    #[command(flatten)]
    tsne: EmbeddingArgs,
    /// Level whose landmarks and embedding colour the volume (0 = flat t-SNE of all voxels:
    /// position mode, or full mode with --nn hnsw).
    #[arg(long, default_value_t = 1)]
    level: usize,
    /// Renderer mode.
    #[arg(long, value_enum, default_value_t = ModeArg::Full)]
    mode: ModeArg,
    /// Nearest-landmark backend of full mode.
    #[arg(long, value_enum, default_value_t = NnArg::Cell)]
    nn: NnArg,
    /// Transfer function: `auto` (`labels` on labelled data, else `embedding`), `labels` (one
    /// colour per ground-truth class of the landmarks' own voxels; needs labelled data),
    /// `embedding` (every landmark coloured by its place in the embedding, at low opacity; the
    /// background — voxels with every attribute at its channel's minimum — transparent),
    /// `empty` (nothing visible: the thesis's timing setting), `random` (every landmark its own
    /// random colour at opacity 0.3: the worst case for accuracy, where every wrong nearest
    /// landmark shows), or a JSON preset file painted on this level's embedding.
    #[arg(long, default_value = "auto")]
    tf: String,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "512x512", value_parser = super::data::parse_size)]
    size: (u32, u32),
    /// Step between samples, in voxels.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_STEP)]
    step: f32,
    /// Accumulated opacity at which a ray stops; 1 never stops a ray early.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_EARLY_TERMINATION)]
    early_termination: f32,
    /// Camera on an orbit around the volume: AZIMUTH,ELEVATION in degrees.
    #[arg(long, default_value = "35,25", value_parser = parse_pair)]
    orbit: (f32, f32),
    /// Camera position in world units (the box spans 0..dims·spacing); overrides --orbit.
    #[arg(long, value_parser = parse_triple, requires = "target")]
    eye: Option<[f32; 3]>,
    /// Point the camera looks at (with --eye).
    #[arg(long, value_parser = parse_triple)]
    target: Option<[f32; 3]>,
    /// Camera up direction (with --eye).
    #[arg(long, value_parser = parse_triple, default_value = "0,0,1")]
    up: [f32; 3],
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 35.0)]
    fov: f32,
    #[command(flatten)]
    clip: super::ClipArg,
    /// Background colour R,G,B in 0..1.
    #[arg(long, value_parser = parse_triple, default_value = "0,0,0")]
    background: [f32; 3],
    /// HNSW search beam of --nn hnsw.
    #[arg(long, default_value_t = HnswParams::default().ef)]
    ef: usize,
    /// Cell backend: answer cells whose corners share one landmark without interpolating.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    cell_shortcut: bool,
    /// Entries of the best-first search's candidate list of --nn cell and cell-list-descent
    /// (1 = plain greedy descent; more agrees more with exact, at more distances per sample).
    #[arg(long, default_value_t = CellParams::default().beam, value_parser = parse_beam)]
    cell_beam: usize,
    /// Effort of --nn cell-exact's set builder, ROUNDS/REFERENCES/PIVOTS: passes that use the
    /// survivors nearest the cell's centre as references / how many / simplex pivots of the
    /// matrix-game certificate (0: single references only). More effort, shorter sets, slower
    /// builds; the answers are exact whatever the setting.
    #[arg(long, default_value = "0/48/0", value_parser = parse_cell_exact)]
    cell_exact: CellExactParams,
    /// 2D positions of the voxels in position mode.
    #[arg(long, value_enum, default_value_t = PositionRuleArg::MaxInfluence)]
    position_rule: PositionRuleArg,
    /// TF raster resolution (square) of position mode.
    #[arg(long, default_value_t = crate::tf::raster::DEFAULT_RESOLUTION)]
    raster: usize,
    /// Write the image here (PNG).
    #[arg(long, value_name = "IMG.png")]
    out: PathBuf,
    /// Also render with the exact backend (full mode of the same level) and report sample
    /// agreement, PSNR against it and the share of differing pixels. With `--nn tree` (and
    /// skipping on) the timed frame settles cells and a second frame, recorded without
    /// settling, gives the sample agreement.
    #[arg(long)]
    reference: bool,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
    /// Also report what a click on pixel PX,PY picks (row 0 at the top): the first visible
    /// sample of its ray, its nearest voxel and, in full mode, its landmark by exact search
    /// (`pick` in the JSON summary).
    #[arg(long, value_name = "PX,PY", value_parser = parse_pixel)]
    pick: Option<[u32; 2]>,
    /// Empty-space skipping. Position mode: rays pass the cells whose samples no painted
    /// texel can colour (and jump over bricks of 8³ such cells) without interpolating;
    /// `empty_space` in the JSON summary says what it skipped and cost. Full-data mode with
    /// `--nn cell-exact`: samples in cells whose candidate set holds no visible landmark are
    /// neither interpolated nor searched (`interpolated_samples` in the summary counts those
    /// that were; off with --reference, which records every sample's landmark). With
    /// `--nn tree`: a cell whose every sample provably has its nearest landmark among
    /// landmarks of one colour takes that colour, transparent or not, without a search
    /// (`settled_samples`). It changes no pixel.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    skip_empty: bool,
}

fn parse_pixel(s: &str) -> Result<[u32; 2], String> {
    let [x, y] = crate::pipeline::options::parse_floats::<2>(s)?;
    if x < 0.0 || y < 0.0 || x.fract() != 0.0 || y.fract() != 0.0 {
        return Err(format!("`{s}`: a pixel is two whole numbers X,Y"));
    }
    Ok([x as u32, y as u32])
}

pub(crate) fn parse_pair(s: &str) -> Result<(f32, f32), String> {
    crate::pipeline::options::parse_floats::<2>(s).map(|[a, b]| (a, b))
}

fn parse_triple(s: &str) -> Result<[f32; 3], String> {
    crate::pipeline::options::parse_floats::<3>(s)
}

/// What colours the level: one RGBA per landmark and the TF raster of position mode.
struct Colouring {
    landmark_colours: Vec<Rgba>,
    raster: TfRaster,
}

/// Parses `--cell-exact ROUNDS/REFERENCES/PIVOTS`.
fn parse_cell_exact(text: &str) -> Result<CellExactParams, String> {
    let parts: Vec<usize> = text
        .split('/')
        .map(|x| x.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected ROUNDS/REFERENCES/PIVOTS (three counts), got {text:?}"))?;
    match parts[..] {
        [refine_rounds, max_references, certificate_iterations] if max_references >= 1 => {
            Ok(CellExactParams {
                refine_rounds,
                max_references,
                certificate_iterations,
            })
        }
        _ => Err(format!(
            "expected ROUNDS/REFERENCES/PIVOTS with at least one reference, got {text:?}"
        )),
    }
}

fn colouring(
    args: &RenderArgs,
    volume: &Volume,
    original_voxel: &[u32],
    embedding: &[[f32; 2]],
) -> Result<Colouring> {
    let bounds = Bounds::of_points(embedding).context("the embedding has no extent")?;
    let r = args.raster;
    Ok(match args.tf.as_str() {
        "auto" | "embedding" => {
            let colours = if args.tf == "auto" {
                DefaultColours::of(volume)
            } else {
                DefaultColours::embedding(volume)
            };
            let landmark_colours = colours.landmark_colours(volume, embedding, original_voxel)?;
            let raster = LabelTf::raster(embedding, &landmark_colours, r)?;
            Colouring {
                landmark_colours,
                raster,
            }
        }
        "labels" => {
            let labels = volume.labels().context(
                "--tf labels needs labelled data (the phantom, or --label-file); give --tf \
                 auto, embedding or FILE",
            )?;
            let tf = LabelTf::for_table(labels, volume.label_table());
            let landmark_colours = tf.landmark_colours(labels, original_voxel)?;
            let raster = LabelTf::raster(embedding, &landmark_colours, r)?;
            Colouring {
                landmark_colours,
                raster,
            }
        }
        "random" => {
            let landmark_colours =
                crate::tf::random_landmark_colours(embedding.len(), crate::tf::RANDOM_TF_SEED);
            let raster = LabelTf::raster(embedding, &landmark_colours, r)?;
            Colouring {
                landmark_colours,
                raster,
            }
        }
        "empty" => Colouring {
            landmark_colours: vec![[0.0; 4]; embedding.len()],
            raster: TfRaster::from_tf(&TransferFunction::default(), bounds, r, r)?,
        },
        file => {
            let tf = Preset::load(std::path::Path::new(file))?.transfer_function();
            tf.validate()?;
            Colouring {
                landmark_colours: tf.landmark_colours(embedding),
                raster: TfRaster::from_tf(&tf, bounds, r, r)?,
            }
        }
    })
}

/// The level's maps; level 0 (the flat baseline, a landmark per voxel) has none, and only
/// what hnsw and position mode need (each voxel sits at its own embedding position).
fn level_maps(
    args: &RenderArgs,
    volume: &Volume,
    loaded: &crate::pipeline::Loaded,
) -> Result<Option<LevelMaps>> {
    let levels = &loaded.hierarchy.levels;
    if args.level == 0 {
        if args.mode == ModeArg::Full && args.nn != NnArg::Hnsw || args.reference {
            bail!(
                "level 0 (flat t-SNE, a landmark per voxel) renders with --mode position or \
                 --mode full --nn hnsw, without --reference (exact search over every voxel is \
                 out of reach)"
            );
        }
        return Ok(None);
    }
    // The chained influence map is kept only for the weighted rule (it is large on coarse
    // levels of big volumes); maps without it are cached.
    let keep_influence =
        args.mode == ModeArg::Position && matches!(args.position_rule, PositionRuleArg::Weighted);
    if !keep_influence {
        // 2D-position mode needs only the chain; full-data mode's searches the full maps.
        let maps = if args.mode == ModeArg::Position {
            crate::pipeline::maps::load_or_build_position_maps(
                volume,
                loaded,
                args.level,
                &Bars::default(),
            )?
        } else {
            crate::pipeline::load_or_build_maps(volume, loaded, args.level, &Bars::default())?
        };
        return Ok(Some(maps));
    }
    eprintln!("building the level {} maps…", args.level);
    Ok(Some(LevelMaps::for_level_with(
        volume,
        levels,
        Some(&loaded.hierarchy.knn),
        args.level,
        DEFAULT_THRESHOLD,
        DEFAULT_GRAPH_K,
        keep_influence,
        &Bars::default(),
    )?))
}

/// Runs `render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let clock = Instant::now();
    let volume = args.data.load_for_hierarchy(args.hierarchy.knn)?;
    let seed = args.hierarchy.hsne_seed.unwrap_or(args.data.seed);
    let loaded = args.hierarchy.load_or_build(&volume, args.data.seed)?;
    let h = &loaded.hierarchy;
    if args.level > h.levels.len() {
        bail!(
            "--level {} does not exist: the hierarchy has levels 0 (flat t-SNE) to {}",
            args.level,
            h.levels.len()
        );
    }
    let embedding = load_or_embed(&volume, &loaded, args.level, &args.tsne.params(seed))?;
    let positions_2d = &embedding.embedding.positions;
    let prepare_seconds = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let all_voxels: Vec<u32>;
    let original_voxel: &[u32] = if args.level == 0 {
        all_voxels = (0..volume.voxel_count() as u32).collect();
        &all_voxels
    } else {
        &h.levels[args.level - 1].original_voxel
    };
    let maps = level_maps(args, &volume, &loaded)?;
    let flat_landmarks = match &maps {
        None if args.mode == ModeArg::Full => {
            Some(LandmarkSet::from_volume(&volume, original_voxel)?)
        }
        _ => None,
    };
    let colouring = colouring(args, &volume, original_voxel, positions_2d)?;
    let voxel_positions = match (&maps, args.mode) {
        (Some(m), ModeArg::Position) => Some(m.positions(
            positions_2d,
            match args.position_rule {
                PositionRuleArg::MaxInfluence => PositionRule::MaxInfluence,
                PositionRuleArg::Weighted => PositionRule::WeightedAverage,
            },
        )?),
        (None, ModeArg::Position) => Some(positions_2d.clone()),
        _ => None,
    };
    let landmarks = maps
        .as_ref()
        .map(|m| &m.landmarks)
        .or(flat_landmarks.as_ref());
    // The backend of full mode, and the exact one its answers are checked against.
    let sets_store = crate::pipeline::cell_sets::SetsStore::of(&loaded);
    let prepared = match (args.mode, landmarks) {
        (ModeArg::Full, Some(set)) => {
            full_backend(args, set, maps.as_ref(), (&sets_store, &volume))?
        }
        _ => None,
    };
    let exact = maps.as_ref().map(|m| m.exact());
    let maps_seconds = clock.elapsed().as_secs_f64();

    let world: [f32; 3] = std::array::from_fn(|i| volume.dims()[i] as f32 * volume.spacing()[i]);
    let camera = match (args.eye, args.target) {
        (Some(eye), Some(target)) => Camera::perspective(eye, target, args.up, args.fov),
        _ => Camera::orbit(world, args.orbit.0, args.orbit.1, args.fov, 0.9),
    };
    let settings = RenderSettings {
        width: args.size.0,
        height: args.size.1,
        step: args.step,
        early_termination: args.early_termination,
        background: args.background,
        record_samples: args.reference,
        clip: args.clip.clip_box(volume.dims())?,
    };
    let full = |backend: &dyn NearestLandmark| -> Result<Frame> {
        Ok(render(
            &volume,
            &camera,
            &Mode::Full {
                backend,
                colours: &colouring.landmark_colours,
            },
            &settings,
        )?)
    };
    let mut recorded = None;
    let mut empty_space = serde_json::Value::Null;
    let frame = match args.mode {
        ModeArg::Position => {
            let positions = voxel_positions.as_deref().expect("built for position mode");
            let (frame, skipped) = render_position(
                args,
                (&volume, &camera, &settings),
                positions,
                &colouring.raster,
            )?;
            empty_space = skipped;
            frame
        }
        ModeArg::Full => {
            let backend = prepared
                .as_ref()
                .expect("prepared for full mode")
                .nearest()?;
            let scene = (&volume, &camera, &settings);
            let frame;
            (frame, recorded) = render_full(args, scene, &*backend, &colouring.landmark_colours)?;
            frame
        }
    };
    crate::render::metrics::save_png(&frame.image, &args.out)?;
    if let (Some(sets), Some(m)) = (prepared.as_ref().and_then(|p| p.cell_exact_sets()), &maps) {
        sets_store.save(m, sets, &Bars::default());
    }
    let picked = match args.pick {
        Some(pixel) => {
            let exact = exact.as_ref().map(|e| e as &dyn NearestLandmark);
            let scene = (&volume, &camera, &settings);
            let backends = (args.mode == ModeArg::Full).then_some((exact, prepared.as_ref()));
            pick_summary(
                scene,
                pixel,
                backends,
                voxel_positions.as_deref(),
                &colouring,
            )?
        }
        None => serde_json::Value::Null,
    };
    let reference = match &exact {
        Some(exact) if args.reference => {
            reference_summary(args, &frame, recorded.as_ref(), &full(exact)?)?
        }
        None if args.reference => {
            bail!("--reference needs a landmark level (--level 1 or above): level 0 has no maps")
        }
        _ => serde_json::Value::Null,
    };
    let truth = truth_psnr(args, (&volume, &camera, &settings), &frame)?;
    report(
        args,
        &frame,
        positions_2d.len(),
        [prepare_seconds, maps_seconds],
        prepared.as_ref(),
        maps.as_ref(),
        &reference,
        truth,
        [picked, empty_space],
    )
}

/// A full-mode frame of `backend`. A backend that settles cells does so only in frames that
/// do not record every sample's landmark: with --reference the timed, saved frame is such a
/// frame, and a second one, recorded, comes back to give the sample agreement.
fn render_full(
    args: &RenderArgs,
    (volume, camera, settings): (&Volume, &Camera, &RenderSettings),
    backend: &dyn NearestLandmark,
    colours: &[crate::tf::Rgba],
) -> Result<(Frame, Option<Frame>)> {
    let mode = Mode::Full { backend, colours };
    if args.reference && backend.settling_tree().is_some() {
        let unrecorded = RenderSettings {
            record_samples: false,
            ..*settings
        };
        let frame = render(volume, camera, &mode, &unrecorded)?;
        Ok((frame, Some(render(volume, camera, &mode, settings)?)))
    } else {
        Ok((render(volume, camera, &mode, settings)?, None))
    }
}

/// Full mode's backend over `landmarks` as the arguments choose it; a cell-exact backend
/// starts from the sets earlier runs built and stored.
fn full_backend<'a>(
    args: &RenderArgs,
    landmarks: &'a LandmarkSet,
    maps: Option<&'a LevelMaps>,
    (store, volume): (
        &crate::pipeline::cell_sets::SetsStore,
        &'a crate::volume::Volume,
    ),
) -> Result<Option<PreparedBackend<'a>>> {
    let choice = match args.nn.backend(args.ef, args.cell_beam, args.cell_shortcut) {
        Backend::CellExact(_) => Backend::CellExact(args.cell_exact),
        choice => choice,
    };
    let mut p = PreparedBackend::new(choice, landmarks, maps, volume, &Bars::default())?;
    p.set_skip_empty(args.skip_empty);
    Ok(Some(match (choice, maps) {
        (Backend::CellExact(params), Some(m)) => {
            p.with_cell_exact_sets(store.load(volume, m, params, &Bars::default()))?
        }
        _ => p,
    }))
}

/// A position-mode frame, with empty-space skipping unless `--skip-empty false`, and the
/// skipping's summary (`null` without it).
fn render_position(
    args: &RenderArgs,
    (volume, camera, settings): (&crate::volume::Volume, &Camera, &RenderSettings),
    positions: &[[f32; 2]],
    raster: &crate::tf::TfRaster,
) -> Result<(Frame, serde_json::Value)> {
    let skipping = args
        .skip_empty
        .then(|| EmptySpace::new(volume, positions, raster))
        .transpose()?;
    let frame = render(
        volume,
        camera,
        &Mode::Position {
            positions,
            raster,
            filter: RasterFilter::Nearest,
            skip: skipping.as_ref().map(|s| &s.occupancy),
        },
        settings,
    )?;
    let summary = skipping
        .as_ref()
        .map_or(serde_json::Value::Null, |s| s.summary(&frame));
    Ok((frame, summary))
}

/// Position mode's empty-space skipping for one frame, with what building it cost.
struct EmptySpace {
    occupancy: crate::render::skip::Occupancy,
    footprint_seconds: f64,
    occupancy_seconds: f64,
}

impl EmptySpace {
    fn new(
        volume: &crate::volume::Volume,
        positions: &[[f32; 2]],
        raster: &crate::tf::TfRaster,
    ) -> Result<Self> {
        use crate::render::skip::{Occupancy, PositionFootprints};
        let clock = std::time::Instant::now();
        let footprints =
            PositionFootprints::new(crate::mapping::SampleGrid::of(volume), positions, raster)?;
        let footprint_seconds = clock.elapsed().as_secs_f64();
        let clock = std::time::Instant::now();
        let occupancy = Occupancy::new(&footprints, raster, RasterFilter::Nearest)?;
        Ok(Self {
            occupancy,
            footprint_seconds,
            occupancy_seconds: clock.elapsed().as_secs_f64(),
        })
    }

    fn summary(&self, frame: &Frame) -> serde_json::Value {
        serde_json::json!({
            "footprints_seconds": self.footprint_seconds,
            "occupancy_seconds": self.occupancy_seconds,
            "occupied_cell_share": self.occupancy.occupied_share(),
            "occupied_brick_share": self.occupancy.occupied_brick_share(),
            "samples_passed_over": frame.stats.skipped,
        })
    }
}

/// PSNR of `frame` against the ground truth (each sample its nearest voxel's label colour),
/// for the JSON summary of labelled data under the labels TF: it costs a whole render.
fn truth_psnr(
    args: &RenderArgs,
    (volume, camera, settings): (&Volume, &Camera, &RenderSettings),
    frame: &Frame,
) -> Result<Option<f64>> {
    Ok(match volume.labels() {
        Some(labels) if args.json && (args.tf == "labels" || args.tf == "auto") => {
            let tf = LabelTf::for_table(labels, volume.label_table());
            let gt = ground_truth(volume, camera, &tf, settings)?;
            Some(psnr(&gt.image, &frame.image)?)
        }
        _ => None,
    })
}

/// What `--pick` reports: the first visible sample at `pixel` of the frame's `scene`. In
/// full-data mode (`backends` given) its landmark comes from exact search where the level has
/// maps, and from the frame's own backend at level 0.
fn pick_summary(
    (volume, camera, settings): (&Volume, &Camera, &RenderSettings),
    pixel: [u32; 2],
    backends: Option<(Option<&dyn NearestLandmark>, Option<&PreparedBackend>)>,
    positions: Option<&[[f32; 2]]>,
    colouring: &Colouring,
) -> Result<serde_json::Value> {
    let fallback = match backends {
        Some((None, Some(p))) => Some(p.nearest()?),
        _ => None,
    };
    let backend = backends.and_then(|(exact, _)| exact.or(fallback.as_deref()));
    let mode = match (backend, positions) {
        (Some(backend), _) => Mode::Full {
            backend,
            colours: &colouring.landmark_colours,
        },
        (None, Some(positions)) => Mode::Position {
            positions,
            raster: &colouring.raster,
            filter: RasterFilter::Nearest,
            skip: None,
        },
        (None, None) => bail!("--pick: nothing to pick with"),
    };
    let found = crate::render::cpu::pick(volume, camera, &mode, settings, pixel)?;
    Ok(serde_json::to_value(found)?)
}

/// What `--reference` reports: `frame` against `exact_frame`, the exact backend's, with the
/// sample agreement of `recorded` when the frame itself could not record its samples.
fn reference_summary(
    args: &RenderArgs,
    frame: &Frame,
    recorded: Option<&Frame>,
    exact_frame: &Frame,
) -> Result<serde_json::Value> {
    let samples = recorded.unwrap_or(frame);
    let agreement = match (&samples.samples, &exact_frame.samples) {
        (Some(a), Some(b)) if args.mode == ModeArg::Full => Some(sample_agreement(b, a)?.share()),
        _ => None,
    };
    Ok(serde_json::json!({
        "sample_agreement": agreement,
        "psnr_vs_exact_db": psnr(&exact_frame.image, &frame.image)?,
        "differing_pixel_share": differing_pixel_share(&exact_frame.image, &frame.image, 0)?,
        "exact_frame_seconds": exact_frame.stats.wall_seconds,
        // The recorded frame that gave the agreement, when it is not the timed one.
        "agreement_frame": recorded.map(|f| serde_json::json!({
            "seconds": f.stats.wall_seconds,
            "interpolated_samples": f.stats.interpolated,
        })),
    }))
}

/// Prints the frame's summary: JSON on stdout with --json, else one line on stderr.
/// `seconds` are those of loading (hierarchy, embedding) and of the maps and index.
#[allow(clippy::too_many_arguments)]
fn report(
    args: &RenderArgs,
    frame: &Frame,
    landmarks: usize,
    seconds: [f64; 2],
    prepared: Option<&PreparedBackend>,
    maps: Option<&LevelMaps>,
    reference: &serde_json::Value,
    truth: Option<f64>,
    [picked, empty_space]: [serde_json::Value; 2],
) -> Result<()> {
    let st = &frame.stats;
    let cpu = |ns: u64| ns as f64 * 1e-9;
    let summary = serde_json::json!({
        "level": args.level,
        "landmarks": landmarks,
        "mode": args.mode,
        "nn": (args.mode == ModeArg::Full).then_some(args.nn),
        "tf": args.tf,
        "size": [args.size.0, args.size.1],
        "step": args.step,
        "early_termination": args.early_termination,
        "threads": st.threads,
        "seconds": {
            "frame": st.wall_seconds,
            "load_hierarchy_and_embedding": seconds[0],
            "level_maps_and_index": seconds[1],
            "cpu_ray_setup": cpu(st.ray_setup_ns),
            "cpu_interpolation": cpu(st.interpolation_ns),
            "cpu_nn": cpu(st.classify_ns),
            "cpu_compositing": cpu(st.compositing_ns),
        },
        "samples": st.samples,
        "interpolated_samples": st.interpolated,
        // The tree backend's cell verdicts: runs of samples in one cell judged, and samples
        // whose colour a verdict settled without a search.
        "cells_judged": st.cells_judged,
        "settled_samples": st.settled,
        "rays": st.rays,
        "rays_hit": st.rays_hit,
        "rays_terminated_early": st.terminated_early,
        "ns_per_sample_cpu": st.ns_per_sample(),
        "cell_list_mean_len": prepared
            .and_then(PreparedBackend::cell_lists)
            .map(CellLists::mean_len),
        // The tree backend's searches: distances per sample, as a share of the level.
        "tree_scan": prepared
            .and_then(PreparedBackend::landmark_tree)
            .map(crate::mapping::LandmarkTree::scan),
        "cell_exact_effort": (args.mode == ModeArg::Full && args.nn == NnArg::CellExact)
            .then_some(args.cell_exact),
        // The sets the frame held (the cells its rays reached, built now or loaded from the
        // store): count, length, the build time of those built now.
        "cell_exact_sets": prepared
            .and_then(PreparedBackend::cell_exact_sets)
            .map(CellExactSets::length_stats),
        // Of those, the sets loaded from the store (built by earlier runs).
        "cell_exact_sets_loaded": prepared
            .and_then(PreparedBackend::cell_exact_sets)
            .map(CellExactSets::given),
        "level_maps_search": maps.map(|m| m.search),
        "level_maps_verification": maps.and_then(|m| m.verification),
        "level_maps_scope": maps.map(|m| m.scope),
        "sample_agreement": reference.get("sample_agreement"),
        "psnr_vs_exact_db": reference.get("psnr_vs_exact_db"),
        "differing_pixel_share_vs_exact": reference.get("differing_pixel_share"),
        "exact_frame_seconds": reference.get("exact_frame_seconds"),
        "agreement_frame": reference.get("agreement_frame"),
        "psnr_vs_ground_truth_db": truth,
        "pick": picked,
        "empty_space": empty_space,
        "out": args.out,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        eprintln!(
            "wrote {} ({}×{}, level {}, {:?}{}): frame {:.3} s, {} samples",
            args.out.display(),
            args.size.0,
            args.size.1,
            args.level,
            args.mode,
            if args.mode == ModeArg::Full {
                format!(" {:?}", args.nn)
            } else {
                String::new()
            },
            st.wall_seconds,
            st.samples
        );
    }
    Ok(())
}
