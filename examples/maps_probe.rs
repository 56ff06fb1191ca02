//! Level maps by brute force against graph search on the phantom, with a synthetic level of
//! every `nth` voxel: build seconds of each and how often the searched maps agree.
//! `cargo run --release --no-default-features --example maps_probe -- X Y Z [nth] [skip-exact]`
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{every_nth_voxel, LevelMaps, MapSearch};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::time::Instant;

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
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
    let clock = Instant::now();
    let graph = LevelMaps::build_with(&volume, &landmarks, None, 16, MapSearch::Graph, &NoProgress)
        .unwrap();
    println!(
        "graph search: {:.1} s (graph {:.1} s, searches and check {:.1} s), check {:?}",
        clock.elapsed().as_secs_f64(),
        graph.seconds.graph,
        graph.seconds.nearest,
        graph.verification
    );
    if get(4, 0) == 0 {
        let clock = Instant::now();
        let exact =
            LevelMaps::build_with(&volume, &landmarks, None, 16, MapSearch::Exact, &NoProgress)
                .unwrap();
        let share = |a: &[u32], b: &[u32]| {
            a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
        };
        println!(
            "brute force: {:.1} s; agreement over every voxel {:.4}, every cell centre {:.4}",
            clock.elapsed().as_secs_f64(),
            share(&graph.nearest, &exact.nearest),
            share(&graph.cell_nearest, &exact.cell_nearest)
        );
    }
}
