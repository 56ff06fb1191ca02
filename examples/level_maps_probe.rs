//! Level maps of a real, cached hierarchy, stage by stage and design by design: where the
//! first build of a level's maps spends its time, and which landmark graph gives the same
//! answers for less (the voxels' own kNN lists, then an NN-descent over the landmarks).
//! Agreement is over every voxel and cell centre against brute force. `PROBE_PRODUCT=1`
//! instead builds each level's maps as the product does, then saves and loads them through
//! the maps cache, timed (`PROBE_CHAIN_CACHED=1`: the chain taken from the maps an earlier
//! run cached). With
//! `PROBE_WHOLE_ROWS=1` it also times the chain that keeps whole rows and checks that both
//! give the same strongest landmarks.
//! `cargo run --release --no-default-features --example level_maps_probe -- HIERARCHY.hsne
//! X Y Z LEVELS [exact|noexact] [K/FIRST/REFINE/PASSES/CELL ...]` (the phantom of X×Y×Z × 26, seed 1, min–max normalised, as
//! `preprocess phantom --dims X,Y,Z` built it; LEVELS like `1,2,3`).
use hsne_volume::dr::cache;
use hsne_volume::dr::influence::{max_influence_landmarks, DEFAULT_THRESHOLD};
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{GraphSource, LevelMaps, MapSearch, MapSearchParams};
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
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = std::path::PathBuf::from(&args[0]);
    let dims = [1, 2, 3].map(|i| args[i].parse::<usize>().expect("X Y Z"));
    let levels: Vec<usize> = args[4].split(',').map(|s| s.parse().unwrap()).collect();
    let with_exact = args.get(5).is_none_or(|s| s != "noexact");
    // K/FIRST/REFINE/PASSES/CELL settings after the first five arguments.
    let mut settings: Vec<MapSearchParams> = args
        .iter()
        .skip(6)
        .map(|s| {
            let v: Vec<usize> = s.split('/').map(|x| x.parse().expect("numbers")).collect();
            MapSearchParams {
                graph_k: v[0],
                first_beam: v[1],
                refine_beam: v[2],
                refine_passes: v[3],
                cell_beam: v[4],
            }
        })
        .collect();
    if settings.is_empty() {
        settings.push(MapSearchParams::default());
    }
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
    let hierarchy = cache::load(&path, key).expect("hierarchy");
    println!(
        "{} voxels, hierarchy loaded in {:.1} s, {} threads",
        volume.voxel_count(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    let share = |a: &[u32], b: &[u32]| {
        a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
    };
    if std::env::var("PROBE_PRODUCT").is_ok() {
        for level in levels {
            product_maps(&volume, &hierarchy, key, &path, level);
        }
        return;
    }
    for level in levels {
        let lv = &hierarchy.levels[level - 1];
        let nnz: Vec<usize> = (0..lv.transition.nrows())
            .map(|r| lv.transition.row(r).0.len())
            .collect();
        let mut sorted = nnz.clone();
        sorted.sort_unstable();
        println!(
            "level {level}: {} landmarks; transition row nonzeros median {} p1 {} p99 {}",
            lv.len(),
            sorted[sorted.len() / 2],
            sorted[sorted.len() / 100],
            sorted[sorted.len() * 99 / 100]
        );
        let clock = Instant::now();
        let best = max_influence_landmarks(&hierarchy.levels, level, DEFAULT_THRESHOLD);
        println!(
            "  chaining the influence (max-influence landmark per voxel): {:.1} s",
            clock.elapsed().as_secs_f64()
        );
        if std::env::var("PROBE_WHOLE_ROWS").is_ok() {
            let clock = Instant::now();
            let mut old = Vec::with_capacity(best.len());
            hsne_volume::dr::influence::visit_chained_rows(
                &hierarchy.levels,
                level,
                DEFAULT_THRESHOLD,
                |_, row| {
                    old.push(
                        row.into_iter()
                            .min_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)))
                            .map(|e| e.0),
                    )
                },
            );
            let same = old.iter().zip(&best).filter(|(a, b)| a == b).count();
            println!(
                "  whole chained rows (visit_chained_rows): {:.1} s; same strongest landmark on \
                 {:.5} of voxels",
                clock.elapsed().as_secs_f64(),
                same as f64 / best.len() as f64
            );
        }
        let exact = with_exact.then(|| exact_maps(&volume, &lv.original_voxel, &path, level));
        if let Some((nearest, _)) = &exact {
            let best_agrees = best
                .iter()
                .zip(nearest)
                .filter(|(b, n)| **b == Some(**n))
                .count() as f64
                / nearest.len() as f64;
            println!("  max-influence landmark = nearest landmark: {best_agrees:.4} of voxels");
        }
        let runs = settings
            .iter()
            .map(|&s| (GraphSource::VoxelLists, s))
            .chain(std::iter::once((
                GraphSource::Descent,
                MapSearchParams::default(),
            )));
        for (source, setting) in runs {
            let clock = Instant::now();
            let maps = LevelMaps::build_searched_from(
                &volume,
                &hierarchy.levels,
                Some(&hierarchy.knn),
                level,
                Some(best.clone()),
                16,
                setting,
                source,
                &StageClock(Mutex::new(None)),
            )
            .unwrap();
            let agreement = exact
                .as_ref()
                .map(|e| (share(&maps.nearest, &e.0), share(&maps.cell_nearest, &e.1)));
            println!(
                "  {source:?} {setting:?}: {:.1} s (graph {:.1} s, searches and check {:.1} s), sample check \
                 {:?}, agreement over every voxel / cell centre {agreement:?}",
                clock.elapsed().as_secs_f64(),
                maps.seconds.graph,
                maps.seconds.nearest,
                maps.verification
                    .map(|v| (v.voxel_agreement, v.cell_agreement, v.graph_recall)),
            );
        }
    }
}

/// Brute-force nearest landmark of every voxel and cell centre, kept beside the hierarchy
/// (`PATH.exact-levelN`) so that a rerun need not pay for it again.
fn exact_maps(
    volume: &hsne_volume::volume::Volume,
    original_voxel: &[u32],
    path: &std::path::Path,
    level: usize,
) -> (Vec<u32>, Vec<u32>) {
    let file = path.with_extension(format!("exact-level{level}"));
    let n = volume.voxel_count();
    if let Ok(bytes) = std::fs::read(&file) {
        let all: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        if all.len() == n + volume.grid_voxel_count() {
            let (a, b) = all.split_at(n);
            return (a.to_vec(), b.to_vec());
        }
    }
    let clock = Instant::now();
    let e = LevelMaps::build_with(
        volume,
        original_voxel,
        None,
        16,
        MapSearch::Exact,
        &NoProgress,
    )
    .unwrap();
    println!("  brute force: {:.1} s", clock.elapsed().as_secs_f64());
    let bytes: Vec<u8> = e
        .nearest
        .iter()
        .chain(&e.cell_nearest)
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(&file, bytes).expect("writing the brute-force maps");
    (e.nearest, e.cell_nearest)
}

/// The maps as `render`, `compare`, `bench` and the viewer build them
/// ([`LevelMaps::for_level_with`] with the hierarchy's kNN lists, without a kept influence
/// map), stage by stage; then saved and loaded again through the maps cache, timed.
fn product_maps(
    volume: &hsne_volume::volume::Volume,
    hierarchy: &hsne_volume::dr::Hierarchy,
    key: u64,
    path: &std::path::Path,
    level: usize,
) {
    use hsne_volume::mapping::cache::{load_maps, maps_key, maps_path_for, save_maps, MapParams};
    let params = MapParams {
        level,
        threshold: DEFAULT_THRESHOLD,
        graph_k: hsne_volume::mapping::DEFAULT_GRAPH_K,
    };
    println!(
        "level {level}: {} landmarks",
        hierarchy.levels[level - 1].len()
    );
    let mkey = maps_key(key, &params);
    let file = maps_path_for(path.parent().unwrap(), level, mkey);
    // `PROBE_CHAIN_CACHED=1`: the max-influence landmarks of the maps cached by an earlier
    // run stand in for the chain, as the chain cache does in the product, so that the stages
    // after the chain can be rerun without it.
    let cached_chain = std::env::var("PROBE_CHAIN_CACHED").is_ok().then(|| {
        let original_voxel = &hierarchy.levels[level - 1].original_voxel;
        let earlier = load_maps(volume, original_voxel, &params, mkey, &file).unwrap();
        earlier
            .max_influence
            .into_iter()
            .map(Some)
            .collect::<Vec<_>>()
    });
    let clock = Instant::now();
    let progress = StageClock(Mutex::new(None));
    let maps = match cached_chain {
        Some(best) => LevelMaps::from_chain(
            volume,
            &hierarchy.levels,
            Some(&hierarchy.knn),
            level,
            (best, 0.0),
            None,
            params.graph_k,
            &progress,
        ),
        None => LevelMaps::for_level_with(
            volume,
            &hierarchy.levels,
            Some(&hierarchy.knn),
            level,
            params.threshold,
            params.graph_k,
            false,
            &progress,
        ),
    }
    .unwrap();
    progress.end();
    println!(
        "  first build: {:.1} s (influence {:.1} s, graph {:.1} s, nearest {:.1} s), search \
         {:?}, sampled check {:?}",
        clock.elapsed().as_secs_f64(),
        maps.seconds.influence,
        maps.seconds.graph,
        maps.seconds.nearest,
        maps.search,
        maps.verification
    );
    let clock = Instant::now();
    save_maps(&maps, &params, mkey, &file).unwrap();
    println!("  saved in {:.1} s", clock.elapsed().as_secs_f64());
    let clock = Instant::now();
    let loaded = load_maps(
        volume,
        &hierarchy.levels[level - 1].original_voxel,
        &params,
        mkey,
        &file,
    )
    .unwrap();
    println!(
        "  cached load: {:.2} s, same maps: {}",
        clock.elapsed().as_secs_f64(),
        loaded.nearest == maps.nearest
            && loaded.cell_nearest == maps.cell_nearest
            && loaded.max_influence == maps.max_influence
    );
}
