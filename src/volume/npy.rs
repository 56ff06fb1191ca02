//! Minimal `.npy` (NumPy format 1.0) writer, so other tools can run on exactly our data.

use super::{Volume, VolumeError};
use std::io::Write;
use std::path::Path;

/// Element types we export.
pub trait NpyElement: bytemuck::Pod {
    /// NumPy's dtype descriptor (little-endian).
    const DESCR: &'static str;
}

impl NpyElement for f32 {
    const DESCR: &'static str = "<f4";
}
impl NpyElement for i32 {
    const DESCR: &'static str = "<i4";
}
impl NpyElement for i64 {
    const DESCR: &'static str = "<i8";
}

/// The 1.0 header for a C-ordered array of `shape`, padded so the data starts 64-byte aligned.
fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Writes `data` (C order, `shape`) as `.npy`, atomically (a temporary file of its own, then
/// rename).
pub fn write<T: NpyElement>(path: &Path, shape: &[usize], data: &[T]) -> Result<(), VolumeError> {
    assert_eq!(
        shape.iter().product::<usize>(),
        data.len(),
        "shape must cover the data"
    );
    let err = |e: std::io::Error| VolumeError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let tmp = super::temporary_path(path, "");
    let result = (|| {
        let mut f = std::io::BufWriter::new(std::fs::File::create_new(&tmp)?);
        f.write_all(&header(T::DESCR, shape))?;
        // Little-endian hosts only write bytes as they are; the crate targets those.
        #[cfg(target_endian = "big")]
        compile_error!("npy export assumes a little-endian host");
        f.write_all(bytemuck::cast_slice(data))?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e));
    }
    std::fs::rename(&tmp, path).map_err(err)
}

/// Exports the attribute block as float32 N×D.
pub fn write_attributes(volume: &Volume, path: &Path) -> Result<(), VolumeError> {
    write(
        path,
        &[volume.voxel_count(), volume.channel_count()],
        volume.attributes_slice(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_well_formed() {
        let h = header("<f4", &[5, 3]);
        assert_eq!(h.len() % 64, 0);
        let text = String::from_utf8_lossy(&h[10..]);
        assert!(text.contains("'shape': (5, 3)"));
        assert!(text.ends_with('\n'));
        assert!(String::from_utf8_lossy(&header("<i8", &[7])).contains("(7,)"));
    }
}
