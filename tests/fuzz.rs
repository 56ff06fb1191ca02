//! Fuzzing of every file reader with proptest: the NIfTI header and voxel path (`.nii`,
//! `.nii.gz`, `.hdr`/`.img`), the TIFF reader (plain, BigTIFF, OME-TIFF, ImageJ; compressed,
//! tiled, planar), the raw sidecar (JSON and data file), the cache files
//! (hierarchy and embedding) and transfer-function presets. (There is no `.npy` reader to
//! fuzz: the crate only writes `.npy`.)
//!
//! Every target gets random bytes and mutations of valid files: bit flips, truncation,
//! inserted bytes, overwritten bytes and header fields set to edge values. Each case must not
//! panic, must return within [`CASE_TIME_LIMIT`], and must allocate no single block larger
//! than [`ALLOCATION_LIMIT`]. Every input here is a few tens of KiB at most, so a larger block
//! means a reader believed a header's sizes before the data was there (the size guard of the
//! volume loaders refuses absurd sizes outright; this checks the claims it lets through are
//! not allocated ahead of the data either). What a reader accepts must also be consistent.
//!
//! `PROPTEST_CASES` sets the cases per target (default 256) and `PROPTEST_RNG_SEED` the seed
//! (default fixed, so CI runs the same cases every time):
//! `PROPTEST_CASES=100000 cargo test --release --test fuzz -- --nocapture`.

mod common;

use hsne_volume::dr::cache;
use hsne_volume::dr::tsne::{Embedding, Repulsion, TsneParams};
use hsne_volume::dr::Hierarchy;
use hsne_volume::tf::preset::Preset;
use hsne_volume::volume::{nifti_io, raw, tiff_io, Volume};
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The most one reader call may take (generous: the machine may be shared).
const CASE_TIME_LIMIT: Duration = Duration::from_secs(5);

/// The largest single allocation one reader call may make.
const ALLOCATION_LIMIT: usize = 64 << 20;

/// The seed when `PROPTEST_RNG_SEED` is not set.
const DEFAULT_SEED: u64 = 20261215;

// ---------------------------------------------------------------------------------------
// Harness: the largest allocation per thread, the time and panics of each reader call.

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

/// The system allocator, remembering the largest block each thread asked for.
struct Tracking;

// SAFETY: every call is passed on unchanged to the system allocator.
unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Tracking = Tracking;

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Runs one reader call: it must not panic, must return in time and must not allocate a
/// block over the limit.
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    LARGEST.with(|l| l.set(0));
    let clock = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    let took = clock.elapsed();
    let largest = LARGEST.with(Cell::get);
    let value = result
        .map_err(|p| TestCaseError::fail(format!("{what} panicked: {}", panic_message(&*p))))?;
    if took > CASE_TIME_LIMIT {
        return Err(TestCaseError::fail(format!(
            "{what} took {took:?} (limit {CASE_TIME_LIMIT:?})"
        )));
    }
    if largest > ALLOCATION_LIMIT {
        return Err(TestCaseError::fail(format!(
            "{what} allocated a block of {largest} bytes (limit {ALLOCATION_LIMIT})"
        )));
    }
    Ok(value)
}

/// How often each reader returned what: `ok`, or the error's variant.
#[derive(Default)]
struct Outcomes(std::sync::Mutex<std::collections::BTreeMap<String, usize>>);

impl Outcomes {
    fn record<T, E: std::fmt::Debug>(&self, reader: &str, result: &Result<T, E>) {
        let kind = match result {
            Ok(_) => "ok".to_string(),
            Err(e) => {
                let debug = format!("{e:?}");
                let end = debug.find([' ', '(', '{']).unwrap_or(debug.len());
                debug[..end].to_string()
            }
        };
        *self
            .0
            .lock()
            .unwrap()
            .entry(format!("{reader} {kind}"))
            .or_default() += 1;
    }

    fn report(&self, target: &str) {
        let tally = self.0.lock().unwrap();
        let line: Vec<String> = tally.iter().map(|(k, n)| format!("{k}: {n}")).collect();
        eprintln!("fuzz {target} outcomes: {}", line.join(", "));
    }
}

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

/// Runs `test` on `cases()` inputs from `strategy`, reporting the count and time.
fn fuzz<S: Strategy>(
    target: &str,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) {
    let defaults = Config::default();
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        rng_seed: match defaults.rng_seed {
            RngSeed::Random => RngSeed::Fixed(DEFAULT_SEED),
            fixed => fixed,
        },
        ..defaults
    };
    let seed = config.rng_seed;
    let mut runner = TestRunner::new(config);
    let clock = Instant::now();
    let result = runner.run(&strategy, test);
    eprintln!(
        "fuzz {target}: {} cases (seed {seed}) in {:.1} s: {}",
        cases(),
        clock.elapsed().as_secs_f64(),
        if result.is_ok() { "ok" } else { "FAILED" }
    );
    if let Err(e) = result {
        panic!("fuzz {target}: {e}");
    }
}

// ---------------------------------------------------------------------------------------
// Mutations of valid files.

/// One change to a file's bytes; positions are taken modulo the length.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Overwrite(usize, Vec<u8>),
    /// Header field `.0` of the format's table set to the low bytes of `.1` (little-endian).
    Field(usize, u64),
}

/// Byte offset and width of a header field.
type Field = (usize, usize);

/// Values that break headers: small counts, signed extremes, and float specials.
fn edge_value() -> impl Strategy<Value = u64> {
    let f = |v: f32| v.to_bits() as u64;
    prop_oneof![
        0u64..=16,
        Just(u64::MAX),
        Just(i16::MAX as u64),
        Just(0x8000),
        Just(0xffff),
        Just(i32::MAX as u64),
        Just(0x8000_0000),
        Just(f(f32::NAN)),
        Just(f(f32::INFINITY)),
        Just(f(f32::NEG_INFINITY)),
        Just(f(-1.0)),
        Just(f(-0.0)),
        Just(f(1e38)),
        Just(f(352.0)),
        Just(f(1e9)),
        Just(f(0.5)),
        any::<u64>(),
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => (any::<usize>(), 0..8u8).prop_map(|(at, bit)| Mutation::FlipBit(at, bit)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => (any::<usize>(), vec(any::<u8>(), 1..32)).prop_map(|(at, b)| Mutation::Insert(at, b)),
        1 => (any::<usize>(), vec(any::<u8>(), 1..16))
            .prop_map(|(at, b)| Mutation::Overwrite(at, b)),
        3 => (any::<usize>(), edge_value()).prop_map(|(f, v)| Mutation::Field(f, v)),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    vec(mutation(), 1..6)
}

/// `seed` with `mutations` applied; `fields` is the format's header table (may be empty).
fn mutate(seed: &[u8], mutations: &[Mutation], fields: &[Field]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for m in mutations {
        let len = v.len();
        match m {
            Mutation::FlipBit(at, bit) if len > 0 => v[at % len] ^= 1 << bit,
            Mutation::FlipBit(..) => {}
            Mutation::Truncate(keep) => v.truncate(keep % (len + 1)),
            Mutation::Insert(at, bytes) => {
                let at = at % (len + 1);
                v.splice(at..at, bytes.iter().copied());
            }
            Mutation::Overwrite(at, bytes) => {
                let at = at % (len + 1);
                for (i, &b) in bytes.iter().enumerate() {
                    match v.get_mut(at + i) {
                        Some(x) => *x = b,
                        None => v.push(b),
                    }
                }
            }
            Mutation::Field(f, value) if !fields.is_empty() => {
                let (at, width) = fields[f % fields.len()];
                if at + width <= len {
                    v[at..at + width].copy_from_slice(&value.to_le_bytes()[..width]);
                }
            }
            Mutation::Field(..) => {}
        }
    }
    v
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn gunzip(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(bytes), &mut out).unwrap();
    out
}

/// What every accepted volume must satisfy.
fn check_volume(what: &str, v: &Volume) -> Result<(), TestCaseError> {
    let [x, y, z] = v.dims();
    prop_assert_eq!(x * y * z, v.voxel_count(), "{}: dims and voxels", what);
    prop_assert!(v.channel_count() >= 1, "{}: no channel", what);
    prop_assert!(
        v.spacing().iter().all(|s| s.is_finite() && *s > 0.0),
        "{}: spacing {:?}",
        what,
        v.spacing()
    );
    prop_assert!(
        v.attributes_slice().iter().all(|a| a.is_finite()),
        "{}: non-finite value",
        what
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------
// NIfTI.

/// NIfTI-1 header fields: sizeof_hdr, dim[0..8], intent_code, datatype, bitpix, slice_start,
/// pixdim[0..8], vox_offset, scl_slope, scl_inter, slice_end, xyzt_units, qform/sform codes,
/// magic and the extender.
fn nifti_fields() -> Vec<Field> {
    let mut f = vec![(0, 4)];
    f.extend((0..8).map(|i| (40 + 2 * i, 2)));
    f.extend([(68, 2), (70, 2), (72, 2), (74, 2)]);
    f.extend((0..8).map(|i| (76 + 4 * i, 4)));
    f.extend([(108, 4), (112, 4), (116, 4), (120, 2), (123, 1), (252, 2)]);
    f.extend([(254, 2), (344, 4), (348, 4), (348, 1)]);
    f
}

/// Every fixture, decompressed, plus an int32 label file.
fn nifti_seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut seeds: Vec<Vec<u8>> = std::fs::read_dir(common::data(""))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().contains(".nii"))
            .map(|p| {
                let bytes = std::fs::read(&p).unwrap();
                if p.extension().is_some_and(|e| e == "gz") {
                    gunzip(&bytes)
                } else {
                    bytes
                }
            })
            .collect();
        seeds.sort();
        let dir = common::tempdir();
        let p = dir.path().join("labels.nii");
        let labels: Vec<i32> = (0..60).map(|i| i * 1_000_003).collect();
        common::write_nifti(&p, [5, 4, 3], &labels);
        seeds.push(std::fs::read(&p).unwrap());
        seeds
    })
}

/// How a case's bytes reach the reader.
#[derive(Debug, Clone)]
enum Container {
    /// As `.nii`.
    Plain,
    /// Compressed, as `.nii.gz`.
    Gzip,
    /// The seed compressed, then the mutations applied to the compressed bytes.
    MutateCompressed,
    /// Uncompressed bytes under a `.nii.gz` name.
    NotGzip,
    /// Header (magic `ni1`, vox_offset 0) as `.hdr`, the voxels after it as `.img`.
    Pair,
}

#[derive(Debug, Clone)]
enum NiftiCase {
    Random(Vec<u8>, Container),
    Mutated(usize, Vec<Mutation>, Container),
}

fn container() -> impl Strategy<Value = Container> {
    prop_oneof![
        3 => Just(Container::Plain),
        2 => Just(Container::Gzip),
        1 => Just(Container::MutateCompressed),
        1 => Just(Container::NotGzip),
        1 => Just(Container::Pair),
    ]
}

fn nifti_case() -> impl Strategy<Value = NiftiCase> {
    let seeds = nifti_seeds().len();
    prop_oneof![
        1 => (vec(any::<u8>(), 0..1024), container())
            .prop_map(|(b, c)| NiftiCase::Random(b, c)),
        6 => (0..seeds, mutations(), container())
            .prop_map(|(s, m, c)| NiftiCase::Mutated(s, m, c)),
    ]
}

/// Writes the case into `dir`; returns the path to give the readers.
fn write_nifti_case(dir: &Path, case: &NiftiCase, fields: &[Field]) -> PathBuf {
    let (bytes, container) = match case {
        NiftiCase::Random(b, c) => (b.clone(), c),
        NiftiCase::Mutated(seed, m, Container::MutateCompressed) => {
            let seed = gzip(&nifti_seeds()[*seed]);
            (mutate(&seed, m, &[]), &Container::NotGzip)
        }
        NiftiCase::Mutated(seed, m, Container::Pair) => {
            let mut seed = nifti_seeds()[*seed].clone();
            seed[344..348].copy_from_slice(b"ni1\0");
            seed[108..112].copy_from_slice(&0f32.to_le_bytes());
            (mutate(&seed, m, fields), &Container::Pair)
        }
        NiftiCase::Mutated(seed, m, c) => (mutate(&nifti_seeds()[*seed], m, fields), c),
    };
    let _ = std::fs::remove_file(dir.join("case.img"));
    match container {
        Container::Plain => {
            let p = dir.join("case.nii");
            std::fs::write(&p, bytes).unwrap();
            p
        }
        Container::Gzip => {
            let p = dir.join("case.nii.gz");
            std::fs::write(&p, gzip(&bytes)).unwrap();
            p
        }
        Container::MutateCompressed | Container::NotGzip => {
            let p = dir.join("case.nii.gz");
            std::fs::write(&p, bytes).unwrap();
            p
        }
        Container::Pair => {
            let p = dir.join("case.hdr");
            let split = bytes.len().min(348);
            std::fs::write(&p, &bytes[..split]).unwrap();
            std::fs::write(dir.join("case.img"), &bytes[bytes.len().min(352)..]).unwrap();
            p
        }
    }
}

#[test]
fn fuzz_nifti() {
    let dir = common::tempdir();
    let fields = nifti_fields();
    let outcomes = Outcomes::default();
    fuzz("nifti", nifti_case(), |case| {
        let p = write_nifti_case(dir.path(), &case, &fields);
        let info = guarded("read_info", || nifti_io::read_info(&p))?;
        outcomes.record("read_info", &info);
        for replace in [false, true] {
            let v = guarded("read_volume", || nifti_io::read_volume(&p, replace))?;
            outcomes.record("read_volume", &v);
            if let Ok(v) = v {
                check_volume("read_volume", &v)?;
                let info = info
                    .as_ref()
                    .expect("read_volume accepted what read_info refused");
                prop_assert_eq!(info.dims, v.dims());
            }
        }
        let labels = guarded("read_labels", || nifti_io::read_labels(&p))?;
        outcomes.record("read_labels", &labels);
        if let Ok((info, labels)) = labels {
            prop_assert_eq!(labels.len(), info.dims.iter().product::<usize>());
            prop_assert!(labels.iter().all(|&l| l <= nifti_io::MAX_LABEL));
        }
        Ok(())
    });
    outcomes.report("nifti");
}

// ---------------------------------------------------------------------------------------
// TIFF.

/// Every TIFF fixture (made by tifffile) with its header fields: the count and value of every
/// entry of its first directory.
fn tiff_seeds() -> &'static [(Vec<u8>, Vec<Field>)] {
    static SEEDS: OnceLock<Vec<(Vec<u8>, Vec<Field>)>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(common::data(""))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "tif"))
            .collect();
        paths.sort();
        paths
            .iter()
            .map(|p| {
                let bytes = std::fs::read(p).unwrap();
                let fields = tiff_fields(&bytes);
                (bytes, fields)
            })
            .collect()
    })
}

fn tiff_fields(b: &[u8]) -> Vec<Field> {
    let little = b.starts_with(b"II");
    let uint = |at: usize, n: usize| -> usize {
        let bytes = &b[at..at + n];
        let fold = |v: usize, &x: &u8| (v << 8) | x as usize;
        if little {
            bytes.iter().rev().fold(0, fold)
        } else {
            bytes.iter().fold(0, fold)
        }
    };
    let big = uint(2, 2) == 43;
    let (count_len, entry_len, word) = if big { (8, 20, 8) } else { (2, 12, 4) };
    let ifd = if big { uint(8, 8) } else { uint(4, 4) };
    let n = uint(ifd, count_len);
    let mut fields = vec![(2, 2), (4, word)];
    for k in 0..n {
        let e = ifd + count_len + k * entry_len;
        fields.extend([(e + 2, 2), (e + 4, word), (e + 4 + word, word)]);
    }
    fields
}

#[derive(Debug, Clone)]
enum TiffCase {
    Random(Vec<u8>),
    /// Random bytes after a little-endian header pointing at them.
    RandomDirectory(Vec<u8>),
    Mutated(usize, Vec<Mutation>),
}

fn tiff_case() -> impl Strategy<Value = TiffCase> {
    let seeds = tiff_seeds().len();
    prop_oneof![
        1 => vec(any::<u8>(), 0..512).prop_map(TiffCase::Random),
        1 => vec(any::<u8>(), 0..512).prop_map(TiffCase::RandomDirectory),
        6 => (0..seeds, mutations()).prop_map(|(s, m)| TiffCase::Mutated(s, m)),
    ]
}

#[test]
fn fuzz_tiff() {
    let dir = common::tempdir();
    let path = dir.path().join("case.tif");
    let outcomes = Outcomes::default();
    fuzz("tiff", tiff_case(), |case| {
        let bytes = match &case {
            TiffCase::Random(b) => b.clone(),
            TiffCase::RandomDirectory(b) => [b"II*\0\x08\0\0\0".as_slice(), b].concat(),
            TiffCase::Mutated(s, m) => {
                let (seed, fields) = &tiff_seeds()[*s];
                mutate(seed, m, fields)
            }
        };
        std::fs::write(&path, &bytes).unwrap();
        let info = guarded("tiff read_info", || tiff_io::read_info(&path))?;
        outcomes.record("read_info", &info);
        for replace in [false, true] {
            let v = guarded("tiff read_volume", || tiff_io::read_volume(&path, replace))?;
            outcomes.record("read_volume", &v);
            if let Ok(v) = v {
                check_volume("tiff read_volume", &v)?;
                let info = info
                    .as_ref()
                    .expect("read_volume accepted what read_info refused");
                prop_assert_eq!(info.dims, v.dims());
                prop_assert_eq!(info.channels, v.channel_count());
                prop_assert_eq!(&info.channel_names, &v.channel_names().to_vec());
            }
        }
        Ok(())
    });
    outcomes.report("tiff");
}

// ---------------------------------------------------------------------------------------
// Raw volumes with a JSON sidecar.

/// Valid sidecars with data of the right length.
fn raw_seeds() -> &'static [(String, Vec<u8>)] {
    static SEEDS: OnceLock<Vec<(String, Vec<u8>)>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let bytes = |n: usize| (0..n).map(|i| (i * 37 % 251) as u8).collect::<Vec<u8>>();
        let floats = |n: usize| {
            (0..n)
                .flat_map(|i| (i as f32 * 0.25 - 3.0).to_le_bytes())
                .collect::<Vec<u8>>()
        };
        vec![
            (
                r#"{"dims": [4, 3, 2], "dtype": "uint16", "channels": 2}"#.into(),
                bytes(96),
            ),
            (
                r#"{"dims": [3, 3, 3], "dtype": "float32", "channels": 1,
                    "spacing": [1.0, 2.0, 0.5], "spacing_unit": "um", "layout": "planar",
                    "channel_names": ["a"], "file": "v.raw"}"#
                    .into(),
                floats(27),
            ),
            (
                r#"{"dims": [2, 2, 2], "dtype": "int8", "channels": 3, "layout": "interleaved",
                    "channel_names": ["x", "y", "z"], "spacing_unit": "mm"}"#
                    .into(),
                bytes(24),
            ),
            (
                r#"{"dims": [2, 1, 2], "dtype": "float64", "channels": 2, "layout": "planar"}"#
                    .into(),
                (0..8).flat_map(|i| (i as f64).to_le_bytes()).collect(),
            ),
            (r#"{"dims": [1, 5, 1], "dtype": "int32"}"#.into(), bytes(20)),
        ]
    })
}

#[derive(Debug, Clone)]
enum RawCase {
    /// A seed with its sidecar text and its data mutated; read through the `.raw` name
    /// when `.3`.
    Mutated(usize, Vec<Mutation>, Vec<Mutation>, bool),
    /// A sidecar of random fields (edge values) and random data.
    Fields(serde_json::Value, Vec<u8>, bool),
    /// Random sidecar bytes and data.
    Random(Vec<u8>, Vec<u8>),
}

fn edge_count() -> impl Strategy<Value = serde_json::Value> {
    prop_oneof![
        4 => (1u64..6).prop_map(serde_json::Value::from),
        1 => Just(serde_json::Value::from(0)),
        1 => Just(serde_json::Value::from(u64::MAX)),
        1 => Just(serde_json::Value::from(1u64 << 63)),
        1 => Just(serde_json::Value::from(1u64 << 32)),
        1 => Just(serde_json::Value::from(-1)),
        1 => Just(serde_json::Value::from(1.5)),
        1 => any::<u64>().prop_map(serde_json::Value::from),
    ]
}

fn edge_float() -> impl Strategy<Value = serde_json::Value> {
    prop_oneof![
        4 => Just(serde_json::json!(1.0)),
        1 => Just(serde_json::json!(0.0)),
        1 => Just(serde_json::json!(-1.0)),
        1 => Just(serde_json::json!(1e39)),
        1 => Just(serde_json::json!(1e-46)),
        1 => Just(serde_json::json!("1")),
        1 => any::<f32>().prop_map(|f| serde_json::json!(f)),
    ]
}

fn sidecar_fields() -> impl Strategy<Value = serde_json::Value> {
    let dtype = prop::sample::select(vec![
        "uint8",
        "int8",
        "uint16",
        "int16",
        "uint32",
        "int32",
        "float32",
        "float64",
        "complex64",
        "UINT8",
    ]);
    let file = prop::sample::select(vec![
        None,
        Some("v.raw"),
        Some("missing.raw"),
        Some(""),
        Some("."),
        Some("/dev/null"),
        Some("v.json"),
    ]);
    (
        prop_oneof![3 => vec(edge_count(), 3..=3), 1 => vec(edge_count(), 0..5)],
        dtype,
        prop::option::of(edge_count()),
        prop::option::of(vec(edge_float(), 0..5)),
        prop::option::of(prop::sample::select(vec!["interleaved", "planar", "other"])),
        prop::option::of(vec("[a-z]{0,3}", 0..4)),
        file,
        prop::option::of(prop::sample::select(vec![
            "mm", "um", "m", "unitless", "km",
        ])),
    )
        .prop_map(
            |(dims, dtype, channels, spacing, layout, names, file, unit)| {
                let mut o = serde_json::Map::new();
                o.insert("dims".into(), dims.into());
                o.insert("dtype".into(), dtype.into());
                let mut put = |k: &str, v: Option<serde_json::Value>| {
                    if let Some(v) = v {
                        o.insert(k.into(), v);
                    }
                };
                put("channels", channels);
                put("spacing", spacing.map(Into::into));
                put("layout", layout.map(Into::into));
                put("channel_names", names.map(Into::into));
                put("file", file.map(Into::into));
                put("spacing_unit", unit.map(Into::into));
                serde_json::Value::Object(o)
            },
        )
}

fn raw_case() -> impl Strategy<Value = RawCase> {
    let seeds = raw_seeds().len();
    prop_oneof![
        4 => (0..seeds, vec(mutation(), 0..4), vec(mutation(), 0..3), any::<bool>())
            .prop_map(|(s, j, r, via)| RawCase::Mutated(s, j, r, via)),
        3 => (sidecar_fields(), prop_oneof![Just(Vec::new()), vec(any::<u8>(), 0..256)], any::<bool>())
            .prop_map(|(j, r, via)| RawCase::Fields(j, r, via)),
        1 => (vec(any::<u8>(), 0..256), vec(any::<u8>(), 0..64))
            .prop_map(|(j, r)| RawCase::Random(j, r)),
    ]
}

#[test]
fn fuzz_raw_sidecar() {
    let dir = common::tempdir();
    let (json, data) = (dir.path().join("v.json"), dir.path().join("v.raw"));
    let outcomes = Outcomes::default();
    fuzz("raw sidecar", raw_case(), |case| {
        let (text, bytes, via_raw) = match &case {
            RawCase::Mutated(seed, j, r, via) => {
                let (text, bytes) = &raw_seeds()[*seed];
                (mutate(text.as_bytes(), j, &[]), mutate(bytes, r, &[]), *via)
            }
            RawCase::Fields(value, bytes, via) => {
                (value.to_string().into_bytes(), bytes.clone(), *via)
            }
            RawCase::Random(text, bytes) => (text.clone(), bytes.clone(), false),
        };
        std::fs::write(&json, text).unwrap();
        std::fs::write(&data, bytes).unwrap();
        let path = if via_raw { &data } else { &json };
        for replace in [false, true] {
            let v = guarded("raw::read_volume", || raw::read_volume(path, replace))?;
            outcomes.record("read_volume", &v);
            if let Ok(v) = v {
                check_volume("raw::read_volume", &v)?;
            }
        }
        Ok(())
    });
    outcomes.report("raw sidecar");
}

// ---------------------------------------------------------------------------------------
// Cache files.

const HIERARCHY_KEY: u64 = 0x0123_4567_89ab_cdef;
const EMBEDDING_KEY: u64 = 0x0fed_cba9_8765_4321;

/// A saved hierarchy and a saved embedding.
fn cache_seeds() -> &'static [Vec<u8>; 2] {
    static SEEDS: OnceLock<[Vec<u8>; 2]> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let h = common::phantom_hierarchy([6, 5, 4], 3, 8);
        let e = Embedding {
            positions: (0..40).map(|i| [i as f32, (i * i) as f32 * 0.1]).collect(),
            kl_divergence: 0.5,
            kl_trace: vec![(50, 0.9), (100, 0.5)],
            repulsion: Repulsion::BarnesHut,
            iterations: 100,
        };
        let dir = common::tempdir();
        let (a, b) = (dir.path().join("h.hsne"), dir.path().join("e.hsne"));
        cache::save(&h, HIERARCHY_KEY, &a).unwrap();
        cache::save_embedding(&e, &TsneParams::default(), EMBEDDING_KEY, &b).unwrap();
        [std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap()]
    })
}

/// Cache header fields: magic, version, key, payload length, CRC, the first array length.
const CACHE_FIELDS: [Field; 8] = [
    (0, 8),
    (0, 1),
    (8, 4),
    (12, 8),
    (20, 8),
    (28, 4),
    (32, 8),
    (32, 2),
];

#[derive(Debug, Clone)]
enum CacheCase {
    Random(Vec<u8>),
    /// A seed (0 hierarchy, 1 embedding) mutated; when `.2`, the header's length and CRC are
    /// then made to match the mutated payload, so the payload parser sees it.
    Mutated(usize, Vec<Mutation>, bool),
}

fn cache_case() -> impl Strategy<Value = CacheCase> {
    prop_oneof![
        1 => vec(any::<u8>(), 0..512).prop_map(CacheCase::Random),
        2 => (0..2usize, mutations(), Just(false)).prop_map(|(s, m, r)| CacheCase::Mutated(s, m, r)),
        4 => (0..2usize, mutations(), Just(true)).prop_map(|(s, m, r)| CacheCase::Mutated(s, m, r)),
    ]
}

/// Rewrites the header's payload length and CRC to match the bytes after it.
fn reseal(bytes: &mut [u8]) {
    if bytes.len() >= 32 {
        let len = (bytes.len() - 32) as u64;
        let crc = crc32fast::hash(&bytes[32..]);
        bytes[20..28].copy_from_slice(&len.to_le_bytes());
        bytes[28..32].copy_from_slice(&crc.to_le_bytes());
    }
}

/// What every hierarchy a load returns must satisfy: the indexing the rest of the crate does.
fn check_hierarchy(h: &Hierarchy) -> Result<(), TestCaseError> {
    prop_assert_eq!(h.knn.n, h.voxels);
    prop_assert_eq!(h.knn.neighbours.len(), h.knn.n * h.knn.k);
    prop_assert!(
        h.knn.sq_distances.is_empty(),
        "a hierarchy holds no distances"
    );
    for i in 0..h.knn.n {
        let nbrs = h.knn.neighbours_of(i);
        prop_assert!(nbrs.iter().all(|&j| (j as usize) < h.voxels));
    }
    for (s, level) in h.levels.iter().enumerate() {
        let below = h.points(s);
        prop_assert_eq!(level.previous_index.len(), level.len());
        prop_assert_eq!(level.weights.len(), level.len());
        prop_assert!(level.previous_index.iter().all(|&p| (p as usize) < below));
        prop_assert!(level
            .original_voxel
            .iter()
            .all(|&v| (v as usize) < h.voxels));
        for r in 0..below {
            prop_assert!(level
                .influence
                .row(r)
                .0
                .iter()
                .all(|&c| (c as usize) < level.len()));
        }
        for r in 0..level.len() {
            prop_assert!(level
                .transition
                .row(r)
                .0
                .iter()
                .all(|&c| (c as usize) < level.len()));
        }
    }
    Ok(())
}

#[test]
fn fuzz_cache() {
    let dir = common::tempdir();
    let path = dir.path().join("case.hsne");
    let outcomes = Outcomes::default();
    fuzz("cache", cache_case(), |case| {
        let bytes = match &case {
            CacheCase::Random(b) => b.clone(),
            CacheCase::Mutated(seed, m, resealed) => {
                let mut b = mutate(&cache_seeds()[*seed], m, &CACHE_FIELDS);
                if *resealed {
                    reseal(&mut b);
                }
                b
            }
        };
        std::fs::write(&path, &bytes).unwrap();
        // The key the file claims, so that more cases get past the key check.
        let claimed = bytes
            .get(12..20)
            .map(|k| u64::from_le_bytes(k.try_into().unwrap()));
        for key in [Some(HIERARCHY_KEY), Some(EMBEDDING_KEY), claimed]
            .into_iter()
            .flatten()
        {
            let h = guarded("cache::load", || cache::load(&path, key))?;
            outcomes.record("load", &h);
            if let Ok(h) = h {
                check_hierarchy(&h)?;
            }
            let e = guarded("cache::load_embedding", || {
                cache::load_embedding(&path, key)
            })?;
            outcomes.record("load_embedding", &e);
            if let Ok(e) = e {
                prop_assert!(e.positions.iter().flatten().all(|v| v.is_finite()));
            }
        }
        Ok(())
    });
    outcomes.report("cache");
}

// ---------------------------------------------------------------------------------------
// Transfer-function presets.

const PRESET_EXAMPLE: &str = r#"{
  "version": 1,
  "name": "tissue",
  "widgets": [
    { "kind": "rectangle", "min": [-10.0, -5.0], "max": [3.0, 4.0],
      "colour": [1.0, 0.2, 0.2], "opacity": 0.3 },
    { "kind": "ellipse", "centre": [5.0, 5.0], "radii": [2.0, 1.0],
      "rotation_degrees": 30.0, "colour": [0.2, 0.8, 0.2], "opacity": 0.8 },
    { "kind": "lasso", "points": [[0, 0], [4, 0], [2, 3]],
      "colour": [0.2, 0.2, 1.0], "opacity": 1.0 }
  ]
}"#;

/// JSON values built from the words and numbers a preset uses, nested a few levels.
fn json_value() -> impl Strategy<Value = serde_json::Value> {
    let word = prop::sample::select(vec![
        "version",
        "name",
        "widgets",
        "kind",
        "rectangle",
        "ellipse",
        "lasso",
        "min",
        "max",
        "centre",
        "radii",
        "rotation_degrees",
        "points",
        "colour",
        "opacity",
        "x",
    ]);
    let leaf = prop_oneof![
        Just(serde_json::Value::Null),
        any::<bool>().prop_map(serde_json::Value::from),
        prop::sample::select(vec![0.0, 1.0, 0.5, -1.0, 2.0, 1e39, -1e39, 1e-45, 1e300])
            .prop_map(serde_json::Value::from),
        prop::sample::select(vec![0i64, 1, 2, -1, i64::MAX]).prop_map(serde_json::Value::from),
        word.clone().prop_map(serde_json::Value::from),
    ];
    leaf.prop_recursive(4, 64, 8, move |inner| {
        prop_oneof![
            vec(inner.clone(), 0..8).prop_map(serde_json::Value::from),
            vec((word.clone(), inner), 0..8).prop_map(|kv| {
                serde_json::Value::Object(kv.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
            }),
        ]
    })
}

/// A preset's outline with random widgets.
fn preset_value() -> impl Strategy<Value = serde_json::Value> {
    (
        prop::sample::select(vec![
            serde_json::json!(1),
            serde_json::json!(2),
            serde_json::json!(1.0),
        ]),
        vec(json_value(), 0..4),
        vec(
            prop::collection::vec(
                prop::sample::select(vec![0.0, 1.0, 0.5, -1.0, 1e39, 3.5, -0.0]),
                0..12,
            ),
            0..4,
        ),
    )
        .prop_map(|(version, widgets, numbers)| {
            let mut list: Vec<serde_json::Value> = widgets;
            for (i, n) in numbers.iter().enumerate() {
                let at = |k: usize| n.get(k).copied().unwrap_or(0.5);
                let points: Vec<[f64; 2]> = n.chunks(2).map(|c| [c[0], at(1)]).collect();
                list.push(match i % 3 {
                    0 => serde_json::json!({"kind": "rectangle", "min": [at(0), at(1)],
                        "max": [at(2), at(3)], "colour": [at(4), at(5), at(6)], "opacity": at(7)}),
                    1 => serde_json::json!({"kind": "ellipse", "centre": [at(0), at(1)],
                        "radii": [at(2), at(3)], "rotation_degrees": at(8),
                        "colour": [at(4), at(5), at(6)], "opacity": at(7)}),
                    _ => serde_json::json!({"kind": "lasso", "points": points,
                        "colour": [at(4), at(5), at(6)], "opacity": at(7)}),
                });
            }
            serde_json::json!({"version": version, "name": "fuzz", "widgets": list})
        })
}

#[derive(Debug, Clone)]
enum PresetCase {
    Random(Vec<u8>),
    Mutated(Vec<Mutation>),
    Value(serde_json::Value),
}

fn preset_case() -> impl Strategy<Value = PresetCase> {
    prop_oneof![
        1 => vec(any::<u8>(), 0..256).prop_map(PresetCase::Random),
        3 => mutations().prop_map(PresetCase::Mutated),
        2 => json_value().prop_map(PresetCase::Value),
        3 => preset_value().prop_map(PresetCase::Value),
    ]
}

#[test]
fn fuzz_preset() {
    let dir = common::tempdir();
    let path = dir.path().join("case.json");
    let outcomes = Outcomes::default();
    fuzz("preset", preset_case(), |case| {
        let bytes = match &case {
            PresetCase::Random(b) => b.clone(),
            PresetCase::Mutated(m) => mutate(PRESET_EXAMPLE.as_bytes(), m, &[]),
            PresetCase::Value(v) => v.to_string().into_bytes(),
        };
        std::fs::write(&path, &bytes).unwrap();
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let parsed = guarded("Preset::from_json", || Preset::from_json(&text, "fuzz"))?;
        let loaded = guarded("Preset::load", || Preset::load(&path))?;
        outcomes.record("from_json", &parsed);
        outcomes.record("load", &loaded);
        if std::str::from_utf8(&bytes).is_ok() {
            prop_assert_eq!(parsed.is_ok(), loaded.is_ok());
        }
        if let Ok(p) = parsed {
            // What loads writes back, and reads back the same.
            let again = guarded("Preset::to_json", || {
                p.to_json().and_then(|t| Preset::from_json(&t, "again"))
            })?;
            prop_assert_eq!(again.ok(), Some(p.clone()));
            let tf = p.transfer_function();
            guarded("evaluate", || {
                for q in [[0.0, 0.0], [1.0, 1.0], [-3.0, 2.5], [1e30, -1e30]] {
                    let rgba = tf.evaluate(q);
                    assert!(rgba.iter().all(|c| (0.0..=1.0).contains(c)));
                }
            })?;
        }
        Ok(())
    });
    outcomes.report("preset");
}

// ---------------------------------------------------------------------------------------
// Regressions: the smallest inputs the fuzzing found, each of which failed before its fix.

/// bitpix 0 (found) or 8 on float data: the nifti crate sized the voxel data by bitpix, the
/// decoder by the datatype, and indexed past the end (a panic). The datatype now decides.
#[test]
fn regression_nifti_bitpix_that_contradicts_the_datatype() {
    let dir = common::tempdir();
    let field = nifti_fields().iter().position(|&f| f == (72, 2)).unwrap();
    for (i, seed) in nifti_seeds().iter().enumerate() {
        for bitpix in [0i16, 8, -8, i16::MAX] {
            let case = NiftiCase::Mutated(
                i,
                vec![Mutation::Field(field, bitpix as u16 as u64)],
                Container::Plain,
            );
            let p = write_nifti_case(dir.path(), &case, &nifti_fields());
            let got = guarded("read_volume", || nifti_io::read_volume(&p, true)).unwrap();
            std::fs::write(&p, seed).unwrap();
            let want = nifti_io::read_volume(&p, true).unwrap();
            assert_eq!(got.unwrap(), want, "bitpix {bitpix}");
        }
    }
}

fn inconsistent_hierarchy_is_refused(damage: impl FnOnce(&mut Hierarchy)) {
    let dir = common::tempdir();
    let path = dir.path().join("h.hsne");
    std::fs::write(&path, &cache_seeds()[0]).unwrap();
    let mut h = cache::load(&path, HIERARCHY_KEY).unwrap();
    damage(&mut h);
    // `save` writes what it is given, with a valid checksum: only a consistency check on
    // load can refuse it.
    cache::save(&h, HIERARCHY_KEY, &path).unwrap();
    match guarded("cache::load", || cache::load(&path, HIERARCHY_KEY)).unwrap() {
        Err(cache::CacheError::Corrupt { why, .. }) => eprintln!("refused: {why}"),
        other => panic!(
            "an inconsistent hierarchy was trusted: {:?}",
            other.map(|_| ())
        ),
    }
}

/// A payload with a valid checksum whose kNN neighbour points past the voxels (found, with the
/// length and CRC made to match) was loaded and trusted; the crate indexes with it later.
#[test]
fn regression_cache_neighbour_index_out_of_range() {
    inconsistent_hierarchy_is_refused(|h| h.knn.neighbours[3] = h.voxels as u32 + 7);
}

#[test]
fn regression_cache_inconsistent_shapes() {
    inconsistent_hierarchy_is_refused(|h| h.knn.n += 1);
    inconsistent_hierarchy_is_refused(|h| {
        h.knn.neighbours.pop();
    });
    inconsistent_hierarchy_is_refused(|h| h.levels[0].previous_index[0] = h.voxels as u32);
    inconsistent_hierarchy_is_refused(|h| h.levels[0].original_voxel[0] = u32::MAX);
    inconsistent_hierarchy_is_refused(|h| {
        h.levels[0].weights.push(1.0);
    });
    inconsistent_hierarchy_is_refused(|h| h.levels[0].transition.ncols += 1);
    inconsistent_hierarchy_is_refused(|h| {
        let l = &mut h.levels[0].influence;
        l.row_ptr.push(*l.row_ptr.last().unwrap());
    });
}

/// A small `.nii.gz` whose header claims 32767 × 32767 × 2 float32 voxels (8 GiB, which
/// the size guard lets through on a machine with that much memory) had that much reserved
/// before a byte of it was read. What is reserved is now bounded by what the file can hold.
#[test]
fn regression_nifti_gz_claiming_more_than_it_holds_reserves_little() {
    let dir = common::tempdir();
    let mut bytes = std::fs::read(common::data("float64_aniso.nii")).unwrap();
    for (i, d) in [3i16, 32767, 32767, 2].iter().enumerate() {
        bytes[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
    }
    bytes[70..72].copy_from_slice(&16i16.to_le_bytes()); // float32
    for (name, content) in [
        ("claims.nii.gz", gzip(&bytes)),
        ("claims.nii", bytes.clone()),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        let err = guarded("read_volume", || nifti_io::read_volume(&p, false))
            .unwrap()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("truncated") || err.contains("would need"),
            "{name}: {err}"
        );
    }
}
