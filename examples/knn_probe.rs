//! Times the kNN graph's stages on the phantom and prints its recall: a probe for tuning the
//! NN-descent schedule. `cargo run --release --no-default-features --example knn_probe --
//! X Y Z [trees] [expand] [sample] [rounds] [leaf] [reverse] [recall sample] [join]`, where
//! join is 1 for the local-join rounds (the default) and 0 for the pull rounds.
use hsne_volume::dr::knn::{build, KnnParams};
use hsne_volume::dr::progress::Progress;
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::time::Instant;

struct Timed(Instant);
impl Progress for Timed {
    fn stage(&self, name: &str, _total: u64) {
        eprintln!("{:8.1} s  {name}", self.0.elapsed().as_secs_f64());
    }
    fn message(&self, text: &str) {
        eprintln!("{:8.1} s    {text}", self.0.elapsed().as_secs_f64());
    }
}

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let get = |i: usize, d: usize| a.get(i).copied().unwrap_or(d);
    let mut params = KnnParams::default();
    params.descent.trees = get(3, params.descent.trees);
    params.descent.expand = get(4, params.descent.expand);
    params.descent.sample = get(5, params.descent.sample);
    params.descent.max_rounds = get(6, params.descent.max_rounds);
    params.descent.leaf_size = get(7, params.descent.leaf_size);
    params.descent.reverse = get(8, params.descent.reverse);
    params.recall_sample = get(9, params.recall_sample);
    params.descent.local_join = get(10, params.descent.local_join as usize) == 1;
    let mut v = generate(&PhantomParams {
        dims: [get(0, 64), get(1, 64), get(2, 64)],
        ..Default::default()
    })
    .unwrap();
    v.normalise(hsne_volume::volume::Normalisation::MinMax);
    let clock = Instant::now();
    let (_, report, secs) = build(
        v.attributes_slice(),
        v.channel_count(),
        Some(v.dims()),
        &params,
        &Timed(clock),
    );
    eprintln!(
        "{} voxels: {:.1} s, recall {:.4} ({:?})",
        v.voxel_count(),
        clock.elapsed().as_secs_f64(),
        report.recall,
        secs
    );
}
