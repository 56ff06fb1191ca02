//! The flat t-SNE baseline (every voxel embedded, scale 0) of a cached phantom hierarchy,
//! timed iteration by iteration: the affinities, then the cumulative optimisation time and
//! the last block's seconds per iteration every EVERY iterations, with the KL divergence where
//! t-SNE evaluates it. For a partial run at sizes where the whole run does not fit a session,
//! and for the fit of the whole run's time against the number of voxels.
//! `cargo run --release --no-default-features --example flat_tsne_probe -- HIERARCHY.hsne X Y
//! Z EXAGGERATION_ITERATIONS ITERATIONS [EVERY]` (the phantom of X×Y×Z × 26, seed 1, min–max
//! normalised, as `preprocess phantom --dims X,Y,Z` built it; defaults of t-SNE otherwise).
//! The hierarchy's levels are dropped before the embedding (it needs the kNN graph only);
//! the peak resident memory of the embedding is printed. `PROBE_SAVE=1` also saves the embedding beside the hierarchy, under the cache key that
//! `bench` and `render` use for the flat embedding with these parameters.
use hsne_volume::dr::embedding::embed_level;
use hsne_volume::dr::tsne::TsneParams;
use hsne_volume::dr::{cache, Progress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use std::sync::Mutex;
use std::time::Instant;

/// Prints the optimisation's progress every `every` iterations.
struct IterationClock {
    every: u64,
    state: Mutex<ClockState>,
}

struct ClockState {
    stage: String,
    started: Instant,
    block: Instant,
    done: u64,
}

impl Progress for IterationClock {
    fn stage(&self, name: &str, total: u64) {
        let mut s = self.state.lock().unwrap();
        *s = ClockState {
            stage: name.to_string(),
            started: Instant::now(),
            block: Instant::now(),
            done: 0,
        };
        println!("{name}: {total} units");
    }
    fn advance(&self, units: u64) {
        let mut s = self.state.lock().unwrap();
        s.done += units;
        if s.done.is_multiple_of(self.every) {
            println!(
                "  {} {}: {:.1} s so far, {:.3} s per iteration in the last {}",
                s.stage,
                s.done,
                s.started.elapsed().as_secs_f64(),
                s.block.elapsed().as_secs_f64() / self.every as f64,
                self.every
            );
            s.block = Instant::now();
        }
    }
    fn message(&self, text: &str) {
        let s = self.state.lock().unwrap();
        println!("  {text} (iteration {})", s.done + 1);
    }
    fn finish(&self) {
        let s = self.state.lock().unwrap();
        println!(
            "{}: finished in {:.1} s",
            s.stage,
            s.started.elapsed().as_secs_f64()
        );
    }
}

const GIB: f64 = (1u64 << 30) as f64;

fn resident_gib() -> f64 {
    hsne_volume::report::memory::resident_bytes().map_or(f64::NAN, |b| b as f64 / GIB)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 6 {
        eprintln!("usage: flat_tsne_probe HIERARCHY.hsne X Y Z EXAGGERATION_ITERATIONS ITERATIONS [EVERY]");
        std::process::exit(2);
    }
    let path = std::path::PathBuf::from(&args[0]);
    let dims = [1, 2, 3].map(|i| args[i].parse::<usize>().expect("X Y Z"));
    let exaggeration_iterations: usize = args[4].parse().expect("exaggeration iterations");
    let iterations: usize = args[5].parse().expect("iterations");
    let every: u64 = args.get(6).map_or(10, |s| s.parse().expect("EVERY"));
    let mut volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    volume.normalise(Normalisation::MinMax);
    let key = path
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("hierarchy-"))
        .map(|h| u64::from_str_radix(h, 16).expect("hex key"))
        .expect("a hierarchy-KEY.hsne file");
    let clock = Instant::now();
    let mut hierarchy = cache::load(&path, key).expect("hierarchy");
    // The flat baseline needs the kNN graph only: the levels go, so that the thesis size's
    // affinities fit beside it (its levels hold about 7 GB).
    hierarchy.levels.clear();
    println!(
        "{} voxels, hierarchy loaded in {:.1} s (levels dropped), {} threads, resident {:.2} GiB",
        volume.voxel_count(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        resident_gib()
    );
    hsne_volume::report::memory::reset_peak();
    let params = TsneParams {
        exaggeration_iterations,
        iterations,
        seed: 1,
        ..TsneParams::default()
    };
    let progress = IterationClock {
        every,
        state: Mutex::new(ClockState {
            stage: String::new(),
            started: Instant::now(),
            block: Instant::now(),
            done: 0,
        }),
    };
    let (embedding, seconds) =
        embed_level(&hierarchy, volume.attributes_slice(), 0, &params, &progress)
            .expect("embedding");
    println!(
        "peak resident during the embedding: {:.2} GiB",
        hsne_volume::report::memory::peak_bytes().map_or(f64::NAN, |b| b as f64 / GIB)
    );
    // Saved where `bench` and `render` look for the flat embedding when the parameters are
    // the product's (the key of the level-3 embedding beside it tells).
    if std::env::var_os("PROBE_SAVE").is_some() {
        let dir = path.parent().expect("a file in a folder");
        let level3 = cache::embedding_path_for(dir, 3, cache::embedding_key(key, 3, &params));
        println!(
            "level 3's embedding under these parameters: {} ({})",
            level3.display(),
            if level3.exists() {
                "present: the product's parameters"
            } else {
                "absent"
            }
        );
        let out = cache::embedding_path_for(dir, 0, cache::embedding_key(key, 0, &params));
        cache::save_embedding(
            &embedding,
            &params,
            cache::embedding_key(key, 0, &params),
            &out,
        )
        .expect("saving the embedding");
        println!("saved {}", out.display());
    }
    println!(
        "flat t-SNE of {} points: affinities {:.1} s, optimisation {:.1} s, {} iterations, \
         repulsion {:?}, KL {:.4}",
        embedding.positions.len(),
        seconds.affinities,
        seconds.optimisation,
        embedding.iterations,
        embedding.repulsion,
        embedding.kl_divergence
    );
}
