//! Level maps by brute force against graph search on the phantom, with a synthetic level of
//! every `nth` voxel: build seconds of each search setting and how often its maps agree with
//! brute force over every voxel and cell centre.
//! `cargo run --release --no-default-features --example maps_probe -- X Y Z [nth] [skip-exact]
//! [K/FIRST/REFINE/PASSES[/CELL] ...]` (default: the shipped setting only).
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{every_nth_voxel, LevelMaps, MapSearch, MapSearchParams};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::time::Instant;

fn parse_setting(s: &str) -> MapSearchParams {
    let v: Vec<usize> = s
        .split('/')
        .map(|x| x.parse().expect("K/FIRST/REFINE/PASSES[/CELL]"))
        .collect();
    MapSearchParams {
        graph_k: v[0],
        first_beam: v[1],
        refine_beam: v[2],
        refine_passes: v[3],
        cell_beam: v.get(4).copied().unwrap_or(v[1]),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let a: Vec<usize> = args
        .iter()
        .take(5)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let mut settings: Vec<MapSearchParams> =
        args.iter().skip(5).map(|s| parse_setting(s)).collect();
    if settings.is_empty() {
        settings.push(MapSearchParams::default());
    }
    let get = |i: usize, d: usize| a.get(i).copied().unwrap_or(d);
    let dims = [get(0, 64), get(1, 64), get(2, 64)];
    let volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    let landmarks = every_nth_voxel(volume.voxel_count(), get(3, 7));
    println!(
        "{} voxels, {} landmarks, {} threads",
        volume.voxel_count(),
        landmarks.len(),
        rayon::current_num_threads()
    );
    let exact = (get(4, 0) == 0).then(|| {
        let clock = Instant::now();
        let exact =
            LevelMaps::build_with(&volume, &landmarks, None, 16, MapSearch::Exact, &NoProgress)
                .unwrap();
        println!("brute force: {:.1} s", clock.elapsed().as_secs_f64());
        exact
    });
    let share = |a: &[u32], b: &[u32]| {
        a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
    };
    for setting in settings {
        let clock = Instant::now();
        let graph =
            LevelMaps::build_searched(&volume, &landmarks, 16, setting, &NoProgress).unwrap();
        let agreement = exact.as_ref().map(|e| {
            (
                share(&graph.nearest, &e.nearest),
                share(&graph.cell_nearest, &e.cell_nearest),
            )
        });
        println!(
            "{setting:?}: {:.1} s (graph {:.1} s, searches and check {:.1} s), sample check {:?}, \
             agreement over every voxel / cell centre {agreement:?}",
            clock.elapsed().as_secs_f64(),
            graph.seconds.graph,
            graph.seconds.nearest,
            graph
                .verification
                .map(|v| (v.voxel_agreement, v.cell_agreement)),
        );
    }
}
