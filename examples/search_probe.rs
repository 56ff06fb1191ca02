//! Seeded best-first searches over a random level of uniform attributes and a random
//! 48-neighbour graph (at 900,000 landmarks the rows are far beyond cache), one thread:
//! microseconds per search at a list length, and a checksum of the answers.
//! `cargo run --release --no-default-features --example search_probe -- [landmarks] [beam]
//! [searches]`
use hsne_volume::mapping::{seeded_search, LandmarkGraph, LandmarkSet};
use std::time::Instant;

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let get = |i: usize, d: usize| a.get(i).copied().unwrap_or(d);
    let (l, beam, searches, d, k) = (get(0, 900_000), get(1, 64), get(2, 20_000), 26, 48);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let attributes: Vec<f32> = (0..l * d)
        .map(|_| (next() % 1000) as f32 / 1000.0)
        .collect();
    let ids: Vec<u32> = (0..l as u32).collect();
    let set = LandmarkSet::new(&attributes, d, &ids).expect("set");
    let graph_rows: Vec<u32> = (0..l * k).map(|_| (next() % l as u64) as u32).collect();
    let graph = LandmarkGraph::nearest_of(&graph_rows, k, k);
    let queries: Vec<(Vec<f32>, Vec<u32>)> = (0..searches)
        .map(|_| {
            let q: Vec<f32> = (0..set.stride())
                .map(|c| {
                    if c < d {
                        (next() % 1000) as f32 / 1000.0
                    } else {
                        0.0
                    }
                })
                .collect();
            let seeds = (0..8).map(|_| (next() % l as u64) as u32).collect();
            (q, seeds)
        })
        .collect();
    let clock = Instant::now();
    let mut check = 0u64;
    for (q, seeds) in &queries {
        check += seeded_search(&set, &graph, q, seeds.iter().copied(), beam).unwrap() as u64;
    }
    let s = clock.elapsed().as_secs_f64();
    println!(
        "{l} landmarks, list {beam}: {:.2} µs per search (checksum {check})",
        s / searches as f64 * 1e6
    );
}
