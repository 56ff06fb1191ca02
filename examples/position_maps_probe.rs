//! A level's first visit in 2D-position mode against its full maps, on a hierarchy cached by
//! `preprocess` (which also stored every level's chain): per level, the position scope from
//! the stored chain, then the full maps from the same chain (what full-data mode builds on its
//! first visit), then their cached load, each timed, with the max-influence landmarks of both
//! compared voxel by voxel. Nothing is written to the cache but the full maps, as the product
//! writes them.
//! `cargo run --release --no-default-features --example position_maps_probe -- --cache DIR
//! --levels 3,2,1 DATA...` with `preprocess`'s data arguments (`phantom --dims X,Y,Z`, or files
//! with `--downsample`, `--mask`, ...), so that the volume is the one the hierarchy was built on.
use clap::Parser;
use hsne_volume::cli::DataArgs;
use hsne_volume::dr::NoProgress;
use hsne_volume::pipeline::hierarchy::load_cached_in;
use hsne_volume::pipeline::load_or_build_maps;
use hsne_volume::pipeline::maps::load_or_build_position_maps;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

/// Prints how long each stage took when the next one starts.
struct StageClock(Mutex<Option<(String, Instant)>>);

impl StageClock {
    fn end(&self) {
        if let Some((name, at)) = self.0.lock().unwrap().take() {
            println!("    {name}: {:.2} s", at.elapsed().as_secs_f64());
        }
    }
}

impl hsne_volume::dr::Progress for StageClock {
    fn stage(&self, name: &str, _total: u64) {
        self.end();
        *self.0.lock().unwrap() = Some((name.to_string(), Instant::now()));
    }
    fn finish(&self) {
        self.end();
    }
    fn note(&self, text: &str) {
        println!("    note: {text}");
    }
}

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    data: DataArgs,
    /// The cache folder `preprocess` wrote the hierarchy and its chains to.
    #[arg(long)]
    cache: PathBuf,
    /// Levels, in the order visited, e.g. 3,2,1.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    levels: Vec<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let loaded = load_cached_in(&args.cache)?;
    let volume = args.data.load_for_hierarchy(loaded.hierarchy.knn.k)?;
    println!(
        "{} rows of {} grid voxels × {} channels, hierarchy {} loaded in {:.1} s, {} threads",
        volume.voxel_count(),
        volume.grid_voxel_count(),
        volume.channel_count(),
        loaded.path.display(),
        loaded.seconds,
        rayon::current_num_threads()
    );
    let clock_of = StageClock(Mutex::new(None));
    for level in args.levels {
        println!(
            "level {level}: {} landmarks",
            loaded.hierarchy.levels[level - 1].len()
        );
        let clock = Instant::now();
        let positions = load_or_build_position_maps(&volume, &loaded, level, &clock_of)?;
        clock_of.end();
        let positions_s = clock.elapsed().as_secs_f64();
        println!(
            "  2D-position maps ({:?}): {positions_s:.2} s, {} voxels without a chain",
            positions.scope, positions.fallback_voxels
        );
        let clock = Instant::now();
        let full = load_or_build_maps(&volume, &loaded, level, &clock_of)?;
        clock_of.end();
        let full_s = clock.elapsed().as_secs_f64();
        let t = full.seconds;
        println!(
            "  full maps: {full_s:.1} s (chain {:.1}, graphs {:.1}, nearest {:.1}); verification {:?}",
            t.influence, t.graph, t.nearest, full.verification
        );
        let same = positions
            .max_influence
            .iter()
            .zip(&full.max_influence)
            .filter(|(a, b)| a == b)
            .count();
        println!(
            "  max-influence landmark equal on {same} of {} voxels",
            full.max_influence.len()
        );
        let clock = Instant::now();
        let again = load_or_build_maps(&volume, &loaded, level, &NoProgress)?;
        println!(
            "  full maps cached load: {:.2} s (full: {})",
            clock.elapsed().as_secs_f64(),
            again.is_full()
        );
        let clock = Instant::now();
        let stored = load_or_build_position_maps(&volume, &loaded, level, &NoProgress)?;
        println!(
            "  2D-position mode's next visit: {:.2} s (the stored full maps: {})",
            clock.elapsed().as_secs_f64(),
            stored.is_full()
        );
    }
    Ok(())
}
