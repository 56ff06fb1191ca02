//! Level maps of a cached hierarchy over real files, three ways side by side: brute force, from
//! the voxels' own kNN lists, and by search on an NN-descent landmark graph; agreement over
//! every voxel and cell centre. The data arguments are `preprocess`'s (files, `--downsample`,
//! `--mask`, `--normalise`, ...), so the volume is the one the hierarchy was built on.
//! `cargo run --release --no-default-features --example real_maps_probe -- --hierarchy
//! CACHE/hierarchy-KEY.hsne --levels 1 FILES... --downsample 2 --mask auto`
use clap::Parser;
use hsne_volume::cli::DataArgs;
use hsne_volume::dr::cache;
use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{GraphSource, LevelMaps, MapSearch, MapSearchParams};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    data: DataArgs,
    /// The cached hierarchy (`hierarchy-KEY.hsne`) built from the same data arguments.
    #[arg(long)]
    hierarchy: PathBuf,
    /// Levels to compare, e.g. 1,2.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    levels: Vec<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let key = args
        .hierarchy
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("hierarchy-"))
        .and_then(|h| u64::from_str_radix(h, 16).ok())
        .ok_or_else(|| anyhow::anyhow!("a hierarchy-KEY.hsne file"))?;
    let hierarchy = cache::load(&args.hierarchy, key)?;
    let volume = args.data.load_for_hierarchy(hierarchy.knn.k)?;
    println!(
        "{} rows of {} grid voxels × {} channels, k = {}, {} threads",
        volume.voxel_count(),
        volume.grid_voxel_count(),
        volume.channel_count(),
        hierarchy.knn.k,
        rayon::current_num_threads()
    );
    let share = |a: &[u32], b: &[u32]| {
        a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len().max(1) as f64
    };
    for level in args.levels {
        let lv = &hierarchy.levels[level - 1];
        println!(
            "level {level}: {} landmarks, {:.1} per kNN list",
            lv.len(),
            hierarchy.knn.k as f64 * lv.len() as f64 / volume.voxel_count() as f64
        );
        let clock = Instant::now();
        let exact = LevelMaps::build_with(
            &volume,
            &lv.original_voxel,
            None,
            16,
            MapSearch::Exact,
            &NoProgress,
        )?;
        println!("  brute force: {:.1} s", clock.elapsed().as_secs_f64());
        let best = max_influence_landmarks(&hierarchy.levels, level, DEFAULT_THRESHOLD);
        for source in [GraphSource::VoxelLists, GraphSource::Descent] {
            let clock = Instant::now();
            let maps = LevelMaps::build_searched_from(
                &volume,
                &hierarchy.levels,
                Some(&hierarchy.knn),
                level,
                Some(best.clone()),
                16,
                MapSearchParams::default(),
                source,
                &NoProgress,
            )?;
            println!(
                "  {source:?}: {:.1} s (graph {:.1} s, nearest {:.1} s), voxels {:.4}, cell \
                 centres {:.4}, graph recall {:.3}",
                clock.elapsed().as_secs_f64(),
                maps.seconds.graph,
                maps.seconds.nearest,
                share(&maps.nearest, &exact.nearest),
                share(&maps.cell_nearest, &exact.cell_nearest),
                maps.verification.map_or(f64::NAN, |v| v.graph_recall)
            );
        }
    }
    Ok(())
}
