//! `hsne-volume compare`: the same view rendered for each chosen level × mode by the CPU
//! reference renderer, headless, written as single images and as one labelled grid (level,
//! mode, frame time, PSNR against the full-data exact render of the same level).

use super::preprocess::{load_or_embed, EmbeddingArgs, HierarchyArgs};
use super::progress::Bars;
use super::render::{ModeArg, NnArg};
use super::DataArgs;
use crate::dr::NoProgress;
use crate::mapping::PositionRule;
use crate::mapping::{CellParams, HnswParams, LevelMaps};
use crate::pipeline::PreparedBackend;
use crate::render::grid::{cell_path, compose, format_db, GridCell};
use crate::render::metrics::{differing_pixel_share, psnr, save_png};
use crate::render::{render, Camera, Mode, RenderSettings};
use crate::tf::carry::{carry_tf, SourceMap};
use crate::tf::labels::LabelTf;
use crate::tf::preset::Preset;
use crate::tf::{RasterFilter, Rgba, TfRaster};
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// Arguments of `compare`.
#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    hierarchy: HierarchyArgs,
    #[command(flatten)]
    tsne: EmbeddingArgs,
    /// Landmark levels to compare, comma-separated (1 = finest); default: every level.
    #[arg(long = "compare-levels", value_delimiter = ',')]
    compare_levels: Option<Vec<usize>>,
    /// Renderer modes to compare, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "full,position"
    )]
    modes: Vec<ModeArg>,
    /// Nearest-landmark backend of full mode (every cell's PSNR is against `exact`).
    #[arg(long, value_enum, default_value_t = NnArg::Cell)]
    nn: NnArg,
    /// Transfer function: `auto` (the labels TF on labelled data, else every landmark coloured
    /// by its place in its level's embedding, background transparent), `labels` (per
    /// ground-truth class; needs labelled data), or a JSON preset painted on the embedding of
    /// --tf-level and carried to the other levels through original voxels.
    #[arg(long, default_value = "auto")]
    tf: String,
    /// Level the --tf preset was painted on (default: the first compared level).
    #[arg(long)]
    tf_level: Option<usize>,
    /// Size of each render, WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256", value_parser = super::data::parse_size)]
    size: (u32, u32),
    /// Step between samples, in voxels.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_STEP)]
    step: f32,
    /// Camera on an orbit around the volume: AZIMUTH,ELEVATION in degrees.
    #[arg(long, default_value = "35,25", value_parser = super::render::parse_pair)]
    orbit: (f32, f32),
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 35.0)]
    fov: f32,
    #[command(flatten)]
    clip: super::ClipArg,
    /// The grid PNG; the single renders go beside it as `<stem>-level<L>-<mode>.png`.
    #[arg(long, value_name = "GRID.png", default_value = "compare.png")]
    out: PathBuf,
    /// Print a JSON summary (one entry per cell) on stdout.
    #[arg(long)]
    json: bool,
}

/// One level's landmark colours and TF raster.
struct Colouring {
    landmark_colours: Vec<Rgba>,
    raster: TfRaster,
}

/// Runs `compare`.
pub fn run(args: &CompareArgs) -> Result<()> {
    if args.compare_levels.as_ref().is_some_and(Vec::is_empty) || args.modes.is_empty() {
        bail!("--compare-levels and --modes each need at least one value");
    }
    let volume = args.data.load_for_hierarchy(args.hierarchy.knn)?;
    let seed = args.hierarchy.hsne_seed.unwrap_or(args.data.seed);
    let loaded = args.hierarchy.load_or_build(&volume, args.data.seed)?;
    let levels = &loaded.hierarchy.levels;
    let compare_levels: Vec<usize> = args
        .compare_levels
        .clone()
        .unwrap_or_else(|| (1..=levels.len()).collect());
    for &l in &compare_levels {
        if l == 0 || l > levels.len() {
            bail!(
                "--compare-levels: level {l} does not exist; the hierarchy has landmark levels 1 \
                 to {}",
                levels.len()
            );
        }
    }
    let tsne = args.tsne.params(seed);
    // compare renders the backends that need no per-level lists, at their defaults.
    let backend_choice = match args.nn {
        NnArg::CellList | NnArg::CellListDescent => {
            bail!("compare supports --nn exact, cell and hnsw")
        }
        nn => nn.backend(
            HnswParams::default().ef,
            CellParams::default().beam,
            CellParams::default().uniform_shortcut,
        ),
    };
    let world: [f32; 3] = std::array::from_fn(|i| volume.dims()[i] as f32 * volume.spacing()[i]);
    let camera = Camera::orbit(world, args.orbit.0, args.orbit.1, args.fov, 0.9);
    let settings = RenderSettings {
        width: args.size.0,
        height: args.size.1,
        step: args.step,
        early_termination: crate::render::cpu::DEFAULT_EARLY_TERMINATION,
        background: [0.0; 3],
        record_samples: false,
        clip: args.clip.clip_box(volume.dims())?,
    };

    // A preset is painted on one level; the others get its colours through original voxels.
    let source = match args.tf.as_str() {
        "labels" | "auto" => None,
        file => {
            let tf = Preset::load(Path::new(file))?.transfer_function();
            tf.validate()?;
            let level = args.tf_level.unwrap_or(compare_levels[0]);
            if level == 0 || level > levels.len() {
                bail!("--tf-level {level} does not exist");
            }
            let embedding = load_or_embed(&volume, &loaded, level, &tsne)?
                .embedding
                .positions;
            let maps =
                crate::pipeline::load_or_build_maps(&volume, &loaded, level, &Bars::default())?;
            Some((tf, embedding, maps.max_influence))
        }
    };

    if args.tf == "labels" && volume.labels().is_none() {
        bail!("--tf labels needs labelled data (the phantom, or --label-file); give --tf auto or FILE");
    }
    // Worked out once for every level: the labels TF, or the embedding colour map.
    let defaults = source
        .is_none()
        .then(|| crate::pipeline::DefaultColours::of(&volume));
    let mut cells = Vec::new();
    let mut summary = Vec::new();
    for &level in &compare_levels {
        let embedding = load_or_embed(&volume, &loaded, level, &tsne)?
            .embedding
            .positions;
        let maps = crate::pipeline::load_or_build_maps(&volume, &loaded, level, &Bars::default())?;
        let original = maps.landmarks.original_voxel();
        let landmark_colours = match &source {
            // Each level's own default colours: the labels TF, or on unlabelled data the
            // embedding colour map.
            None => defaults
                .as_ref()
                .expect("made when there is no preset")
                .landmark_colours(&volume, &embedding, original)?,
            Some((tf, src_embedding, src_map)) => {
                carry_tf(tf, src_embedding, SourceMap::Landmarks(src_map), original)?
            }
        };
        let colouring = Colouring {
            // The raster of position mode from the landmarks' colours, as `render` makes it.
            raster: LabelTf::raster(
                &embedding,
                &landmark_colours,
                crate::tf::raster::DEFAULT_RESOLUTION,
            )?,
            landmark_colours,
        };
        let exact = maps.exact();
        let reference = render(
            &volume,
            &camera,
            &Mode::Full {
                backend: &exact,
                colours: &colouring.landmark_colours,
            },
            &settings,
        )?;
        for &mode in &args.modes {
            let (cell, entry) = render_cell(
                args,
                &Scene {
                    volume: &volume,
                    camera: &camera,
                    settings: &settings,
                    sets: &crate::pipeline::cell_sets::SetsStore::of(&loaded),
                },
                level,
                mode,
                backend_choice,
                &maps,
                &colouring,
                &reference,
                &embedding,
            )?;
            cells.push(cell);
            summary.push(entry);
        }
    }
    let grid = compose(&cells, args.modes.len())?;
    save_png(&grid, &args.out)?;
    eprintln!("wrote {} ({} cells)", args.out.display(), cells.len());
    if args.json {
        let out = serde_json::json!({
            "grid": args.out,
            "size": [args.size.0, args.size.1],
            "cells": summary,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

/// What every cell of the grid shares: the volume, the camera and the render settings.
struct Scene<'a> {
    volume: &'a crate::volume::Volume,
    camera: &'a Camera,
    settings: &'a RenderSettings,
    /// Where cell-exact starts from the sets earlier runs built, and saves what it built.
    sets: &'a crate::pipeline::cell_sets::SetsStore,
}

/// One cell of the grid (level × mode) and its JSON summary; `reference` is the level's exact
/// full-data frame.
#[allow(clippy::too_many_arguments)]
fn render_cell(
    args: &CompareArgs,
    scene: &Scene,
    level: usize,
    mode: ModeArg,
    backend_choice: crate::pipeline::Backend,
    maps: &LevelMaps,
    colouring: &Colouring,
    reference: &crate::render::Frame,
    embedding: &[[f32; 2]],
) -> Result<(GridCell, serde_json::Value)> {
    let (frame, name) = match mode {
        ModeArg::Full => {
            let mut prepared = PreparedBackend::new(
                backend_choice,
                &maps.landmarks,
                Some(maps),
                scene.volume,
                &NoProgress,
            )?;
            if let crate::pipeline::Backend::CellExact(params) = backend_choice {
                let stored = scene
                    .sets
                    .load(scene.volume, maps, params, &Bars::default());
                prepared = prepared.with_cell_exact_sets(stored)?;
            }
            let backend = prepared.nearest()?;
            let frame = if args.nn == NnArg::Exact {
                reference.clone()
            } else {
                render(
                    scene.volume,
                    scene.camera,
                    &Mode::Full {
                        backend: &*backend,
                        colours: &colouring.landmark_colours,
                    },
                    scene.settings,
                )?
            };
            if let Some(sets) = prepared.cell_exact_sets() {
                scene.sets.save(maps, sets, &Bars::default());
            }
            (frame, format!("full {}", backend.name()))
        }
        ModeArg::Position => {
            let positions = maps.positions(embedding, PositionRule::MaxInfluence)?;
            let frame = render(
                scene.volume,
                scene.camera,
                &Mode::Position {
                    positions: &positions,
                    raster: &colouring.raster,
                    filter: RasterFilter::Nearest,
                    skip: None,
                },
                scene.settings,
            )?;
            (frame, "position".to_string())
        }
    };
    let p = psnr(&reference.image, &frame.image)?;
    let differing = differing_pixel_share(&reference.image, &frame.image, 0)?;
    let mode_name = match mode {
        ModeArg::Full => "full",
        ModeArg::Position => "position",
    };
    let path = cell_path(&args.out, level, mode_name);
    save_png(&frame.image, &path)?;
    let seconds = frame.stats.wall_seconds;
    eprintln!(
        "level {level} {name}: {seconds:.3} s, PSNR vs exact {}",
        format_db(p)
    );
    let cell = GridCell {
        image: frame.image,
        caption: vec![
            format!("level {level} ({} landmarks)", embedding.len()),
            name.clone(),
            format!("{:.0} ms (CPU)", seconds * 1e3),
            format!("PSNR vs exact {}", format_db(p)),
        ],
    };
    let entry = serde_json::json!({
        "level": level,
        "landmarks": embedding.len(),
        "mode": mode,
        "nn": (mode == ModeArg::Full).then_some(args.nn),
        "frame_seconds": seconds,
        "psnr_vs_exact_db": p.is_finite().then_some(p),
        "identical_to_exact": p.is_infinite(),
        "differing_pixel_share_vs_exact": differing,
        "image": path,
    });
    Ok((cell, entry))
}
