//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The JSON a successful command printed on stdout (its stderr in the failure message).
pub fn json_stdout(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// The committed fixture folder.
pub fn data(name: &str) -> PathBuf {
    // The checkout the tests run from (cargo sets it at run time too), so a test binary
    // reused from a build in another checkout still reads this checkout's fixtures.
    let root = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .filter(|r| r.join("tests/data").is_dir())
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    root.join("tests/data").join(name)
}

/// Runs the binary with `args`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Asserts a clean failure: non-zero exit, a message containing `needle`, and no panic.
pub fn assert_clean_failure(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected failure, got success: {stderr}"
    );
    assert_eq!(out.status.code(), Some(1), "exit code, stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panicked: {stderr}");
    assert!(
        stderr.to_lowercase().contains(&needle.to_lowercase()),
        "stderr lacks {needle:?}: {stderr}"
    );
}

/// A temporary folder removed on drop. Written here rather than taken from the `tempfile`
/// crate, whose default features change `rustix`'s and so force a second build of Bevy for
/// tests.
pub struct TempDir(PathBuf);

impl TempDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A fresh, empty temporary folder.
pub fn tempdir() -> TempDir {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let dir = std::env::temp_dir().join(format!(
        "hsne-volume-test-{}-{n}-{nanos}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("create a temporary folder");
    TempDir(dir)
}

/// Writes `values` (x fastest, then y, z) as a 3D NIfTI file of their own datatype with the
/// nifti crate's default header (unit spacing, no scaling); a name ending in `.gz` is
/// compressed.
pub fn write_nifti<T>(path: &Path, dims: [usize; 3], values: &[T])
where
    T: nifti::DataElement + bytemuck::Pod,
{
    use ndarray::ShapeBuilder;
    let array = ndarray::Array3::from_shape_vec((dims[0], dims[1], dims[2]).f(), values.to_vec())
        .expect("values cover the grid");
    nifti::writer::WriterOptions::new(path)
        .compress(path.extension().is_some_and(|e| e == "gz"))
        .write_nifti(&array)
        .expect("write a NIfTI file");
}

/// The values of a little-endian `.npy` file of 4-byte elements, read past its header.
pub fn npy_values_4byte(path: &Path) -> Vec<[u8; 4]> {
    let bytes = std::fs::read(path).expect("read the .npy file");
    let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[10 + header..]
        .chunks_exact(4)
        .map(|c| c.try_into().expect("4 bytes"))
        .collect()
}

/// Runs `export int32_3d.nii.gz --label-file LABELS --labels OUT`: the labels of a 5×5×5
/// grid through the whole command line.
pub fn export_labels(labels: &Path, out: &Path) -> Output {
    run(&[
        "export",
        data("int32_3d.nii.gz").to_str().unwrap(),
        "--label-file",
        labels.to_str().unwrap(),
        "--labels",
        out.to_str().unwrap(),
    ])
}

/// The hierarchy of a normalised phantom of `dims` and `channels` with `k` neighbours.
pub fn phantom_hierarchy(
    dims: [usize; 3],
    channels: usize,
    k: usize,
) -> hsne_volume::dr::Hierarchy {
    use hsne_volume::volume::{phantom, Normalisation};
    let mut v = phantom::generate(&phantom::PhantomParams {
        dims,
        channels,
        seed: 5,
    })
    .expect("a small phantom");
    v.normalise(Normalisation::MinMax);
    let mut p = hsne_volume::dr::HierarchyParams::default();
    p.knn.k = k;
    hsne_volume::dr::build_hierarchy(
        v.attributes_slice(),
        channels,
        None,
        &p,
        &hsne_volume::dr::NoProgress,
    )
    .expect("a hierarchy")
    .0
}

/// Writes the phantom (`dims`, `channels`) as NIfTI into `dir` with `hsne-volume phantom` and
/// returns its attribute file, which carries no labels.
pub fn write_phantom_attributes(dir: &Path, dims: &str, channels: &str) -> PathBuf {
    let out = run(&[
        "phantom",
        "--out",
        dir.to_str().unwrap(),
        "--dims",
        dims,
        "--channels",
        channels,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("phantom_attributes.nii.gz")
}

/// Edge of the phantom inside [`padded_phantom`].
pub const INNER: usize = 10;
/// Zeros on each side of it.
pub const PAD: usize = 4;
/// Edge of the grid.
pub const OUTER: usize = INNER + 2 * PAD;

/// The 10³ phantom (values shifted to ≥ 1) placed off-centre in an 18³ grid of zeros; labels
/// are the phantom's + 1 inside and 0 outside.
pub fn padded_phantom() -> hsne_volume::volume::Volume {
    let p = hsne_volume::volume::phantom::generate(&hsne_volume::volume::phantom::PhantomParams {
        dims: [INNER; 3],
        channels: 5,
        seed: 3,
    })
    .unwrap();
    let d = p.channel_count();
    let n = OUTER.pow(3);
    let mut a = ndarray::Array2::zeros((n, d));
    let mut labels = vec![0u32; n];
    for z in 0..INNER {
        for y in 0..INNER {
            for x in 0..INNER {
                // Shifted by (PAD, PAD - 2, PAD + 1): the foreground box is not centred.
                let v = (x + PAD) + OUTER * ((y + PAD - 2) + OUTER * (z + PAD + 1));
                let i = p.index(x, y, z);
                for c in 0..d {
                    a[[v, c]] = 1.0 + p.voxel(i)[c].abs();
                }
                labels[v] = p.labels().unwrap()[i] + 1;
            }
        }
    }
    hsne_volume::volume::Volume::new(
        [OUTER; 3],
        [1.0, 1.0, 1.5],
        hsne_volume::volume::SpacingUnit::Mm,
        (0..d).map(|c| format!("c{c}")).collect(),
        a,
        Some(labels),
    )
    .unwrap()
}

/// Skips (or, when CI requires GPU tests, fails) with a reason.
pub fn skip_gpu_test(what: &str, reason: &str) {
    if std::env::var("HSNE_VOLUME_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("GPU test required (HSNE_VOLUME_REQUIRE_GPU=1) but it cannot run: {reason}");
    }
    eprintln!("SKIPPED: {what}: {reason}");
}

/// Folders where Vulkan loaders look for driver manifests (ICDs).
pub const ICD_DIRS: [&str; 4] = [
    "/usr/share/vulkan/icd.d",
    "/etc/vulkan/icd.d",
    "/usr/local/share/vulkan/icd.d",
    "/usr/local/etc/vulkan/icd.d",
];

/// Whether a Vulkan driver is installed: a manifest named by `VK_ICD_FILENAMES` /
/// `VK_DRIVER_FILES`, or one in the loader's standard folders (lavapipe's
/// `lvp_icd.*.json`, NVIDIA's `nvidia_icd.json`, …).
pub fn vulkan_driver() -> Option<String> {
    for var in ["VK_DRIVER_FILES", "VK_ICD_FILENAMES"] {
        if let Some(v) = std::env::var_os(var) {
            if std::env::split_paths(&v).any(|p| p.is_file()) {
                return Some(format!("{var}={}", v.to_string_lossy()));
            }
        }
    }
    ICD_DIRS.iter().find_map(|d| {
        std::fs::read_dir(d).ok()?.flatten().find_map(|e| {
            let p = e.path();
            (p.extension().is_some_and(|x| x == "json")).then(|| p.display().to_string())
        })
    })
}
