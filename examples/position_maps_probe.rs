//! A level's first visit in 2D-position mode against its full maps, on a hierarchy cached by
//! `preprocess` (which also stored every level's chain): per level, the position scope from
//! the stored chain, then the full maps from the same chain (what full-data mode builds on its
//! first visit), then their cached load, each timed, with the max-influence landmarks of both
//! compared voxel by voxel. Nothing is written to the cache but the full maps, as the product
//! writes them.
//! `cargo run --release --no-default-features --example position_maps_probe -- CACHE_DIR X Y Z
//! LEVELS` (the phantom of X×Y×Z × 26, seed 1, min–max normalised, as `preprocess phantom
//! --dims X,Y,Z --cache CACHE_DIR` built it; LEVELS like `3,2,1`).
use hsne_volume::dr::NoProgress;
use hsne_volume::pipeline::hierarchy::Loaded;
use hsne_volume::pipeline::load_or_build_maps;
use hsne_volume::pipeline::maps::load_or_build_position_maps;
use hsne_volume::pipeline::store::Store;
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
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

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = std::path::PathBuf::from(&args[0]);
    let dims = [1, 2, 3].map(|i| args[i].parse::<usize>().expect("X Y Z"));
    let levels: Vec<usize> = args[4].split(',').map(|s| s.parse().unwrap()).collect();
    let mut volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    volume.normalise(Normalisation::MinMax);
    // The one hierarchy in the folder, keyed as its name says.
    let (path, key) = std::fs::read_dir(&dir)
        .expect("the cache folder")
        .filter_map(|e| {
            let path = e.ok()?.path();
            let name = path.file_name()?.to_str()?.to_string();
            let hex = name.strip_prefix("hierarchy-")?.strip_suffix(".hsne")?;
            Some((path.clone(), u64::from_str_radix(hex, 16).ok()?))
        })
        .next()
        .expect("a hierarchy-KEY.hsne file in the folder");
    let store = Store::new(Some(dir), false);
    let clock = Instant::now();
    let hierarchy = hsne_volume::dr::cache::load(&path, key).expect("a cached hierarchy");
    println!(
        "{} voxels, hierarchy {} loaded in {:.1} s, {} threads",
        volume.voxel_count(),
        path.display(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    let loaded = Loaded {
        hierarchy,
        path,
        built: None,
        seconds: 0.0,
        key,
        store,
    };
    let clock_of = StageClock(Mutex::new(None));
    for level in levels {
        println!(
            "level {level}: {} landmarks",
            loaded.hierarchy.levels[level - 1].len()
        );
        let clock = Instant::now();
        let positions =
            load_or_build_position_maps(&volume, &loaded, level, &clock_of).expect("position maps");
        clock_of.end();
        let positions_s = clock.elapsed().as_secs_f64();
        println!(
            "  2D-position maps ({:?}): {positions_s:.2} s, {} voxels without a chain",
            positions.scope, positions.fallback_voxels
        );
        let clock = Instant::now();
        let full = load_or_build_maps(&volume, &loaded, level, &clock_of).expect("full maps");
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
        let again = load_or_build_maps(&volume, &loaded, level, &NoProgress).expect("cached");
        println!(
            "  full maps cached load: {:.2} s (full: {})",
            clock.elapsed().as_secs_f64(),
            again.is_full()
        );
        let clock = Instant::now();
        let stored = load_or_build_position_maps(&volume, &loaded, level, &NoProgress)
            .expect("position maps");
        println!(
            "  2D-position mode's next visit: {:.2} s (the stored full maps: {})",
            clock.elapsed().as_secs_f64(),
            stored.is_full()
        );
    }
}
