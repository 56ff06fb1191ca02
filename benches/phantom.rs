//! Phantom generation at the default size (64³ × 26), and at 128³ to show how it scales.
//! `cargo bench --bench phantom`

use criterion::{criterion_group, criterion_main, Criterion};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::hint::black_box;

fn phantom(c: &mut Criterion) {
    let mut group = c.benchmark_group("phantom");
    group.sample_size(10);
    for dims in [[64, 64, 64], [128, 128, 128]] {
        let params = PhantomParams {
            dims,
            ..Default::default()
        };
        group.bench_function(format!("{}x{}x{}x26", dims[0], dims[1], dims[2]), |b| {
            b.iter(|| black_box(generate(&params).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, phantom);
criterion_main!(benches);
