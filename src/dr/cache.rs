//! Saving and loading hierarchies: versioned, checksummed, keyed by the data and the
//! parameters, so a second run loads in seconds and a stale or damaged file is never trusted.
//!
//! File layout (little-endian): magic (8 bytes: `HSNEVOL\0` for a hierarchy, `HSNEEMB\0` for
//! an embedding), format version (u32), key (u64), payload length (u64), CRC-32 of the payload
//! (u32), then the payload. A hierarchy's payload is its parameters as JSON, the kNN graph, the
//! calibration report and every level's arrays; an embedding's is its t-SNE parameters and
//! result as JSON and the positions.

use super::hierarchy::{Hierarchy, HierarchyParams};
use super::hsne::{LandmarkLevel, StopReason};
use super::knn::{KnnGraph, KnnReport};
use super::markov::CalibrationReport;
use super::sparse::Csr;
use super::tsne::{Embedding, TsneParams};
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

const HIERARCHY_MAGIC: &[u8; 8] = b"HSNEVOL\0";
const EMBEDDING_MAGIC: &[u8; 8] = b"HSNEEMB\0";
/// Bumped whenever the payload layout or the algorithm's output changes.
pub const FORMAT_VERSION: u32 = 1;
const HEADER_LEN: u64 = 8 + 4 + 8 + 8 + 4;

/// Why a cache file was not used.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// No file for this key yet.
    #[error("no cache file at {0}")]
    Missing(PathBuf),
    /// Written by another format version or for other data/parameters.
    #[error("cache file {path} is stale ({why})")]
    Stale {
        /// The file.
        path: PathBuf,
        /// What differed.
        why: String,
    },
    /// Checksum mismatch, truncation or undecodable content.
    #[error("cache file {path} is corrupt ({why})")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        why: String,
    },
    /// The file system refused.
    #[error("cache I/O on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// The cache key of `attributes` (with its grid) and `params`.
pub fn key(attributes: &[f32], dims: [usize; 3], channels: usize, params: &HierarchyParams) -> u64 {
    let mut data = crc32fast::Hasher::new();
    data.update(bytemuck::cast_slice(attributes));
    for v in dims.iter().chain(&[channels]) {
        data.update(&(*v as u64).to_le_bytes());
    }
    let mut p = crc32fast::Hasher::new();
    p.update(
        serde_json::to_string(params)
            .expect("params serialise")
            .as_bytes(),
    );
    p.update(&FORMAT_VERSION.to_le_bytes());
    ((data.finalize() as u64) << 32) | p.finalize() as u64
}

/// The file for `key` in `dir`.
pub fn path_for(dir: &Path, key: u64) -> PathBuf {
    dir.join(format!("hierarchy-{key:016x}.hsne"))
}

/// The hierarchy files in `dir` and the keys their names give ([`path_for`]), in name order:
/// what a probe or a person finds in a cache folder `preprocess` wrote.
pub fn hierarchies_in(dir: &Path) -> std::io::Result<Vec<(PathBuf, u64)>> {
    let mut found: Vec<(PathBuf, u64)> = std::fs::read_dir(dir)?
        .filter_map(|e| {
            let path = e.ok()?.path();
            let name = path.file_name()?.to_str()?;
            let hex = name.strip_prefix("hierarchy-")?.strip_suffix(".hsne")?;
            let key = u64::from_str_radix(hex, 16).ok()?;
            Some((path, key))
        })
        .collect();
    found.sort();
    Ok(found)
}

/// The cache key of the embedding of `level` (0 = the flat baseline) of the hierarchy cached
/// under `hierarchy_key`, made with `params`.
pub fn embedding_key(hierarchy_key: u64, level: usize, params: &TsneParams) -> u64 {
    let mut h = crc32fast::Hasher::new();
    h.update(&hierarchy_key.to_le_bytes());
    h.update(&(level as u64).to_le_bytes());
    h.update(
        serde_json::to_string(params)
            .expect("params serialise")
            .as_bytes(),
    );
    h.update(&FORMAT_VERSION.to_le_bytes());
    (hierarchy_key & 0xffff_ffff_0000_0000) | h.finalize() as u64
}

/// The file of the embedding of `level` with `key` in `dir`.
pub fn embedding_path_for(dir: &Path, level: usize, key: u64) -> PathBuf {
    dir.join(format!("embedding-{key:016x}-level{level}.hsne"))
}

/// The default cache folder: `$HSNE_VOLUME_CACHE`, else `$XDG_CACHE_HOME/hsne-volume`, else
/// `~/.cache/hsne-volume`, else `./.hsne-cache`.
pub fn default_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("HSNE_VOLUME_CACHE") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("hsne-volume");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache/hsne-volume");
    }
    PathBuf::from(".hsne-cache")
}

pub(crate) struct CrcWriter<W: Write> {
    inner: W,
    crc: crc32fast::Hasher,
    len: u64,
}

impl<W: Write> Write for CrcWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.crc.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

pub(crate) struct CrcReader<R: Read> {
    inner: R,
    crc: crc32fast::Hasher,
    remaining: u64,
}

impl<R: Read> Read for CrcReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let cap = buf.len().min(self.remaining as usize);
        let n = self.inner.read(&mut buf[..cap])?;
        self.crc.update(&buf[..n]);
        self.remaining -= n as u64;
        Ok(n)
    }
}

pub(crate) fn put_u64(w: &mut impl Write, v: u64) -> std::io::Result<()> {
    w.write_all(&v.to_le_bytes())
}

pub(crate) fn put_slice<T: bytemuck::Pod>(w: &mut impl Write, v: &[T]) -> std::io::Result<()> {
    put_u64(w, v.len() as u64)?;
    w.write_all(bytemuck::cast_slice(v))
}

pub(crate) fn put_csr(w: &mut impl Write, m: &Csr) -> std::io::Result<()> {
    put_u64(w, m.ncols as u64)?;
    let ptr: Vec<u64> = m.row_ptr.iter().map(|&p| p as u64).collect();
    put_slice(w, &ptr)?;
    put_slice(w, &m.cols)?;
    put_slice(w, &m.vals)
}

pub(crate) fn put_json<T: serde::Serialize>(w: &mut impl Write, v: &T) -> std::io::Result<()> {
    put_slice(
        w,
        serde_json::to_string(v).expect("serialisable").as_bytes(),
    )
}

pub(crate) type PayloadWriter = CrcWriter<BufWriter<std::fs::File>>;
pub(crate) type PayloadReader = CrcReader<BufReader<std::fs::File>>;

/// Writes a checksummed file atomically: into a temporary file of its own (see
/// [`crate::volume::temporary_path`]: unique per writer, so two processes or threads saving
/// one key at once never write into one file), synced to disk, then renamed over `path` (and the folder synced), so a
/// reader sees either the old file, no file, or the whole new one. Concurrent writers of one
/// key each rename a complete file; the last rename wins, and as the content depends only on
/// the key, either is right.
pub(crate) fn write_file(
    path: &Path,
    magic: &[u8; 8],
    key: u64,
    payload: impl FnOnce(&mut PayloadWriter) -> std::io::Result<()>,
) -> Result<(), CacheError> {
    let io = |source| CacheError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let tmp = crate::volume::temporary_path(path, "");
    let result = (|| -> std::io::Result<()> {
        let mut file = std::fs::File::create_new(&tmp)?;
        file.write_all(&[0u8; HEADER_LEN as usize])?;
        let mut w = CrcWriter {
            inner: BufWriter::new(file),
            crc: crc32fast::Hasher::new(),
            len: 0,
        };
        payload(&mut w)?;
        w.flush()?;
        let (len, crc) = (w.len, w.crc.clone().finalize());
        let mut file = w.inner.into_inner().map_err(|e| e.into_error())?;
        file.seek(SeekFrom::Start(0))?;
        file.write_all(magic)?;
        file.write_all(&FORMAT_VERSION.to_le_bytes())?;
        file.write_all(&key.to_le_bytes())?;
        file.write_all(&len.to_le_bytes())?;
        file.write_all(&crc.to_le_bytes())?;
        file.sync_all()
    })()
    .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    // The rename itself reaches the disk with the folder's entry; where a folder cannot be
    // synced (some file systems refuse), the rename still happened.
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Saves `h` under `key`, atomically (temporary file, then rename).
pub fn save(h: &Hierarchy, key: u64, path: &Path) -> Result<(), CacheError> {
    write_file(path, HIERARCHY_MAGIC, key, |w| {
        put_json(w, &h.params)?;
        put_u64(w, h.voxels as u64)?;
        put_u64(w, h.channels as u64)?;
        put_knn(w, &h.knn)?;
        put_json(w, &h.knn_report)?;
        put_json(w, &h.calibration)?;
        put_json(w, &h.stopped)?;
        put_u64(w, h.levels.len() as u64)?;
        for l in &h.levels {
            put_level(w, l)?;
        }
        Ok(())
    })
}

/// Writes a kNN graph (the hierarchy file and its checkpoint alike).
pub(crate) fn put_knn(w: &mut impl Write, g: &KnnGraph) -> std::io::Result<()> {
    put_u64(w, g.n as u64)?;
    put_u64(w, g.k as u64)?;
    put_slice(w, &g.neighbours)?;
    put_slice(w, &g.sq_distances)
}

/// Reads what [`put_knn`] wrote; with `distances` false, the distances are read past (and
/// checksummed) but not kept, so only the neighbours take memory.
pub(crate) fn get_knn(r: &mut impl Read, limit: u64, distances: bool) -> std::io::Result<KnnGraph> {
    let n = get_u64(r)? as usize;
    let k = get_u64(r)? as usize;
    let neighbours = get_slice(r, limit)?;
    let sq_distances = if distances {
        get_slice(r, limit)?
    } else {
        skip_slice::<f32>(r, limit)?;
        Vec::new()
    };
    Ok(KnnGraph {
        n,
        k,
        neighbours,
        sq_distances,
    })
}

/// Writes one landmark level's arrays (the hierarchy file and the level checkpoints alike).
pub(crate) fn put_level(w: &mut impl Write, l: &LandmarkLevel) -> std::io::Result<()> {
    put_slice(w, &l.previous_index)?;
    put_slice(w, &l.original_voxel)?;
    put_slice(w, &l.weights)?;
    put_csr(w, &l.influence)?;
    put_csr(w, &l.transition)?;
    w.write_all(&l.unreached_share.to_le_bytes())
}

/// Reads what [`put_level`] wrote.
pub(crate) fn get_level(r: &mut impl Read, limit: u64) -> std::io::Result<LandmarkLevel> {
    let previous_index = get_slice(r, limit)?;
    let original_voxel = get_slice(r, limit)?;
    let weights = get_slice(r, limit)?;
    let influence = get_csr(r, limit)?;
    let transition = get_csr(r, limit)?;
    let mut b = [0u8; 8];
    r.read_exact(&mut b)?;
    Ok(LandmarkLevel {
        previous_index,
        original_voxel,
        weights,
        influence,
        transition,
        unreached_share: f64::from_le_bytes(b),
    })
}

/// Saves an embedding made with `params` under `key`.
pub fn save_embedding(
    e: &Embedding,
    params: &TsneParams,
    key: u64,
    path: &Path,
) -> Result<(), CacheError> {
    write_file(path, EMBEDDING_MAGIC, key, |w| {
        put_json(w, params)?;
        put_json(
            w,
            &(e.kl_divergence, &e.kl_trace, e.repulsion, e.iterations),
        )?;
        let flat: Vec<f32> = e.positions.iter().flatten().copied().collect();
        put_slice(w, &flat)
    })
}

pub(crate) fn get_u64(r: &mut impl Read) -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    r.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

pub(crate) fn get_slice<T: bytemuck::Pod>(
    r: &mut impl Read,
    limit: u64,
) -> std::io::Result<Vec<T>> {
    let n = get_u64(r)?;
    let bytes = n.checked_mul(std::mem::size_of::<T>() as u64);
    if bytes.is_none_or(|b| b > limit) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("array of {n} elements does not fit in the file"),
        ));
    }
    let mut v = vec![T::zeroed(); n as usize];
    r.read_exact(bytemuck::cast_slice_mut(&mut v))?;
    Ok(v)
}

/// Reads past what [`put_slice`] wrote without keeping it.
fn skip_slice<T: bytemuck::Pod>(r: &mut impl Read, limit: u64) -> std::io::Result<()> {
    let n = get_u64(r)?;
    let bytes = n.checked_mul(std::mem::size_of::<T>() as u64);
    let Some(bytes) = bytes.filter(|&b| b <= limit) else {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("array of {n} elements does not fit in the file"),
        ));
    };
    let skipped = std::io::copy(&mut r.take(bytes), &mut std::io::sink())?;
    if skipped != bytes {
        return Err(std::io::ErrorKind::UnexpectedEof.into());
    }
    Ok(())
}

pub(crate) fn get_csr(r: &mut impl Read, limit: u64) -> std::io::Result<Csr> {
    let ncols = get_u64(r)? as usize;
    let ptr: Vec<u64> = get_slice(r, limit)?;
    let m = Csr {
        row_ptr: ptr.iter().map(|&p| p as usize).collect(),
        cols: get_slice(r, limit)?,
        vals: get_slice(r, limit)?,
        ncols,
    };
    let consistent = m.row_ptr.first() == Some(&0)
        && m.row_ptr.last() == Some(&m.cols.len())
        && m.row_ptr.windows(2).all(|w| w[0] <= w[1])
        && m.cols.len() == m.vals.len()
        && m.cols.iter().all(|&c| (c as usize) < ncols);
    if !consistent {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "inconsistent sparse matrix",
        ));
    }
    Ok(m)
}

pub(crate) fn get_json<T: serde::de::DeserializeOwned>(
    r: &mut impl Read,
    limit: u64,
) -> std::io::Result<T> {
    let bytes: Vec<u8> = get_slice(r, limit)?;
    serde_json::from_slice(&bytes)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// Opens a checksummed file, checks its header, parses the payload and verifies the checksum
/// before returning anything.
pub(crate) fn read_file<T>(
    path: &Path,
    magic: &[u8; 8],
    key: u64,
    parse: impl FnOnce(&mut PayloadReader, u64) -> std::io::Result<T>,
) -> Result<T, CacheError> {
    let corrupt = |why: String| CacheError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CacheError::Missing(path.to_path_buf()))
        }
        Err(source) => {
            return Err(CacheError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut r = BufReader::new(file);
    let mut header = [0u8; HEADER_LEN as usize];
    r.read_exact(&mut header)
        .map_err(|e| corrupt(format!("header: {e}")))?;
    if &header[..8] != magic {
        return Err(corrupt("not a cache file of this kind".into()));
    }
    let version = u32::from_le_bytes(header[8..12].try_into().expect("4 bytes"));
    let stored_key = u64::from_le_bytes(header[12..20].try_into().expect("8 bytes"));
    let len = u64::from_le_bytes(header[20..28].try_into().expect("8 bytes"));
    let crc = u32::from_le_bytes(header[28..32].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(CacheError::Stale {
            path: path.to_path_buf(),
            why: format!("format version {version}, this build writes {FORMAT_VERSION}"),
        });
    }
    if stored_key != key {
        return Err(CacheError::Stale {
            path: path.to_path_buf(),
            why: "built for other data or parameters".into(),
        });
    }
    if HEADER_LEN + len != file_len {
        return Err(corrupt(format!(
            "payload of {len} bytes, file has {}",
            file_len.saturating_sub(HEADER_LEN)
        )));
    }
    let mut r = CrcReader {
        inner: r,
        crc: crc32fast::Hasher::new(),
        remaining: len,
    };
    let parsed = parse(&mut r, len).map_err(|e| corrupt(e.to_string()))?;
    if r.remaining != 0 {
        return Err(corrupt(format!("{} unread payload bytes", r.remaining)));
    }
    if r.crc.finalize() != crc {
        return Err(corrupt("checksum mismatch".into()));
    }
    Ok(parsed)
}

/// What the rest of the crate takes for granted of a hierarchy: its arrays agree in length
/// and every index points inside what it indexes. `save` only writes hierarchies that hold
/// it; checking it on load means that a file with a valid checksum but other content is
/// refused as corrupt instead of trusted (and panicking later).
fn check_consistent(h: &Hierarchy) -> Result<(), String> {
    check_knn(&h.knn, h.voxels, false)?;
    let mut below = h.voxels;
    for (i, l) in h.levels.iter().enumerate() {
        check_level(l, i + 1, below, h.voxels)?;
        below = l.len();
    }
    Ok(())
}

/// Whether `knn` is a graph over `voxels` points: n × k entries (n × k distances too with
/// `distances`, none without), every index in range.
pub(crate) fn check_knn(knn: &KnnGraph, voxels: usize, distances: bool) -> Result<(), String> {
    if knn.n != voxels {
        return Err(format!("kNN graph of {} points for {voxels} voxels", knn.n));
    }
    let entries = knn.n.checked_mul(knn.k);
    let want_distances = if distances { entries } else { Some(0) };
    if entries != Some(knn.neighbours.len()) || want_distances != Some(knn.sq_distances.len()) {
        return Err("kNN graph arrays do not hold n × k entries".into());
    }
    if knn.neighbours.iter().any(|&j| j as usize >= knn.n) {
        return Err("kNN neighbour index out of range".into());
    }
    Ok(())
}

/// Whether landmark level `scale` fits on `below` points of the scale under it (of `voxels`
/// voxels) in every length and index.
pub(crate) fn check_level(
    l: &LandmarkLevel,
    scale: usize,
    below: usize,
    voxels: usize,
) -> Result<(), String> {
    let m = l.len();
    if l.previous_index.len() != m || l.weights.len() != m {
        return Err(format!("level {scale}: landmark arrays differ in length"));
    }
    if l.previous_index.iter().any(|&p| p as usize >= below)
        || l.original_voxel.iter().any(|&v| v as usize >= voxels)
    {
        return Err(format!("level {scale}: landmark index out of range"));
    }
    if l.influence.row_ptr.len() != below + 1 || l.influence.ncols != m {
        return Err(format!(
            "level {scale}: influence matrix is not {below} × {m}"
        ));
    }
    if l.transition.row_ptr.len() != m + 1 || l.transition.ncols != m {
        return Err(format!("level {scale}: transition matrix is not {m} × {m}"));
    }
    Ok(())
}

/// Loads the hierarchy cached at `path` if it was saved under `key`; verifies the checksum
/// and the hierarchy's consistency before returning anything.
pub fn load(path: &Path, key: u64) -> Result<Hierarchy, CacheError> {
    let h = read_hierarchy(path, key)?;
    check_consistent(&h).map_err(|why| CacheError::Corrupt {
        path: path.to_path_buf(),
        why,
    })?;
    Ok(h)
}

fn read_hierarchy(path: &Path, key: u64) -> Result<Hierarchy, CacheError> {
    read_file(path, HIERARCHY_MAGIC, key, |r, len| {
        let params: HierarchyParams = get_json(r, len)?;
        let voxels = get_u64(r)? as usize;
        let channels = get_u64(r)? as usize;
        let knn = get_knn(r, len, false)?;
        let knn_report: KnnReport = get_json(r, len)?;
        let calibration: CalibrationReport = get_json(r, len)?;
        let stopped: Option<StopReason> = get_json(r, len)?;
        let count = get_u64(r)?;
        let mut levels = Vec::new();
        for _ in 0..count.min(64) {
            levels.push(get_level(r, len)?);
        }
        Ok(Hierarchy {
            params,
            voxels,
            channels,
            knn,
            knn_report,
            calibration,
            levels,
            stopped,
        })
    })
}

/// Loads the embedding cached at `path` if it was saved under `key`.
pub fn load_embedding(path: &Path, key: u64) -> Result<Embedding, CacheError> {
    read_file(path, EMBEDDING_MAGIC, key, |r, len| {
        let _params: TsneParams = get_json(r, len)?;
        let (kl_divergence, kl_trace, repulsion, iterations) = get_json(r, len)?;
        let flat: Vec<f32> = get_slice(r, len)?;
        if !flat.len().is_multiple_of(2) || flat.iter().any(|v| !v.is_finite()) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "positions are not finite (x, y) pairs",
            ));
        }
        Ok(Embedding {
            positions: flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            kl_divergence,
            kl_trace,
            repulsion,
            iterations,
        })
    })
}
