//! The Rust side of the HNSW side by side (`scripts/compare_hnswlib.sh` runs hnswlib, the C++
//! library of the thesis's renderer, on the same files): for each of hnsw_rs and USearch, an
//! index over every voxel of the phantom (M 16, ef_construction 200, parallel insert on the
//! pool's threads), its build time, and 1-NN queries at ef 8 / 32 / 128 for renderer-like
//! samples (trilinear interpolations at random points of the grid), one query at a time on one
//! thread, with recall against exact search. It writes the points, the queries and their exact
//! answers for the other side.
//!
//! `cargo run --release --no-default-features --example hnsw_side_by_side -- X Y Z D QUERIES
//! OUT_DIR [LIBRARIES]` (LIBRARIES: `hnsw_rs,usearch`, the default, or one of them).

use hsne_volume::dr::walk::WalkRng;
use hsne_volume::mapping::{
    interpolate, padded_len, HnswBackend, HnswParams, LandmarkSet, NearestLandmark, SampleGrid,
    UsearchBackend,
};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::io::Write;
use std::time::Instant;

fn write_raw<T: bytemuck::Pod>(path: &std::path::Path, data: &[T]) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("output file"));
    f.write_all(bytemuck::cast_slice(data)).expect("write");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n = |i: usize| -> usize { args[i].parse().expect("a number") };
    let (dims, channels, queries) = ([n(0), n(1), n(2)], n(3), n(4));
    let out = std::path::PathBuf::from(&args[5]);
    std::fs::create_dir_all(&out).expect("output folder");
    let volume = generate(&PhantomParams {
        dims,
        channels,
        seed: 42,
    })
    .expect("phantom");
    let all: Vec<u32> = (0..volume.voxel_count() as u32).collect();
    let points = LandmarkSet::from_volume(&volume, &all).expect("points");
    let grid = SampleGrid::of(&volume);
    let mut rng = WalkRng::new(7, 0, 0, 0, 0);
    let stride = padded_len(channels);
    let mut samples = vec![0.0f32; queries * stride];
    let mut contexts = Vec::with_capacity(queries);
    for q in 0..queries {
        let p = dims.map(|d| (rng.next_f64() * (d as f64 - 1.0)) as f32);
        let ctx = grid.context(p).expect("unmasked");
        interpolate(
            volume.attributes_slice(),
            channels,
            &ctx,
            &mut samples[q * stride..(q + 1) * stride],
        );
        contexts.push(ctx);
    }
    let exact: Vec<u32> = (0..queries)
        .map(|q| points.nearest(&samples[q * stride..(q + 1) * stride]).0)
        .collect();
    write_raw(&out.join("points.f32"), volume.attributes_slice());
    let dense: Vec<f32> = (0..queries)
        .flat_map(|q| samples[q * stride..q * stride + channels].to_vec())
        .collect();
    write_raw(&out.join("queries.f32"), &dense);
    write_raw(&out.join("exact.u32"), &exact);
    let params = HnswParams {
        parallel_insert: true,
        ..HnswParams::default()
    };
    let libraries = args.get(6).map_or("hnsw_rs,usearch", String::as_str);
    for library in libraries.split(',') {
        let clock = Instant::now();
        let (mut hnsw_rs, mut usearch) = (None, None);
        match library {
            "hnsw_rs" => hnsw_rs = Some(HnswBackend::build(&points, params).expect("index")),
            "usearch" => usearch = Some(UsearchBackend::build(&points, params).expect("index")),
            other => panic!("unknown library {other:?} (hnsw_rs, usearch)"),
        }
        let build_s = clock.elapsed().as_secs_f64();
        let mut rows = Vec::new();
        for ef in [8, 32, 128] {
            let index: &dyn NearestLandmark = match (&mut hnsw_rs, &mut usearch) {
                (Some(h), _) => {
                    h.set_ef(ef);
                    h
                }
                (_, Some(u)) => {
                    u.set_ef(ef);
                    u
                }
                _ => unreachable!("one index is built"),
            };
            let clock = Instant::now();
            let found: Vec<u32> = (0..queries)
                .map(|q| index.nearest(&samples[q * stride..(q + 1) * stride], &contexts[q]))
                .collect();
            let query_us = clock.elapsed().as_secs_f64() * 1e6 / queries as f64;
            let recall =
                found.iter().zip(&exact).filter(|(a, b)| a == b).count() as f64 / queries as f64;
            rows.push(format!(
                "{{\"ef\": {ef}, \"query_us\": {query_us:.2}, \"recall_at_1\": {recall:.4}}}"
            ));
        }
        let name = if library == "usearch" {
            format!("usearch {}", usearch::version())
        } else {
            "hnsw_rs 0.3".to_string()
        };
        println!(
            "{{\"library\": \"{name}\", \"points\": {}, \"dims\": {channels}, \"queries\": \
             {queries}, \"m\": {}, \"ef_construction\": {}, \"build_threads\": {}, \"build_s\": \
             {build_s:.2}, \"search\": [{}]}}",
            points.len(),
            params.m,
            params.ef_construction,
            rayon::current_num_threads(),
            rows.join(", ")
        );
    }
    std::fs::write(
        out.join("meta.json"),
        format!(
            "{{\"points\": {}, \"dims\": {channels}, \"queries\": {queries}}}",
            points.len()
        ),
    )
    .expect("meta");
}
