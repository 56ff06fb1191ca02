//! One t-SNE iteration (attraction, repulsion, update) at 10,000 points with each repulsion
//! method, so that regressions in the optimiser's hot loop show up in review.
//! `cargo bench --no-default-features --bench tsne`
//!
//! P is a random sparse transition matrix (30 entries per row) symmetrised as for a level;
//! the start is a spiral spread like a converged embedding (radius ≈ 40), where the FFT grid
//! has its working size.

use criterion::{criterion_group, criterion_main, Criterion};
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::tsne::{affinities_from_transition, embed, Repulsion, TsneParams};
use hsne_volume::dr::NoProgress;
use std::hint::black_box;

fn problem(n: usize) -> (Csr, Vec<[f32; 2]>) {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let rows = (0..n)
        .map(|i| {
            let mut r: Vec<(u32, f32)> = (0..30)
                .map(|_| ((next() % n as u64) as u32, 1.0 / 30.0))
                .filter(|&(j, _)| j as usize != i)
                .collect();
            let s: f32 = r.iter().map(|e| e.1).sum();
            r.iter_mut().for_each(|e| e.1 /= s);
            r
        })
        .collect();
    let p = affinities_from_transition(&Csr::from_rows(rows, n));
    let init = (0..n)
        .map(|i| {
            let a = i as f32 * 2.399;
            let r = 40.0 * (i as f32 / n as f32).sqrt();
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    (p, init)
}

fn one_iteration(c: &mut Criterion) {
    let (p, init) = problem(10_000);
    let mut group = c.benchmark_group("tsne_iteration_10k");
    group.sample_size(20);
    for (name, repulsion) in [
        ("barnes_hut", Repulsion::BarnesHut),
        ("fft", Repulsion::Fft),
    ] {
        let params = TsneParams {
            exaggeration_iterations: 0,
            iterations: 1,
            repulsion,
            ..TsneParams::default()
        };
        group.bench_function(name, |b| {
            b.iter(|| black_box(embed(&p, &init, &params, "bench", &NoProgress).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, one_iteration);
criterion_main!(benches);
