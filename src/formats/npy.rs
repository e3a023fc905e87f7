//! NumPy `.npy` arrays: little-endian float32, C order (SPEC.md), via the `npyz` crate.

use anyhow::{bail, Context, Result};
use std::path::Path;

/// A float32 array with its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Array {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "shape does not match data"
        );
        Self { shape, data }
    }
}

/// Write `data` with `shape` as `<f4` C-order, atomically.
pub fn write(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        bail!(
            "{}: shape {shape:?} does not match {} values",
            path.display(),
            data.len()
        );
    }
    let shape64: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    crate::atomic::write_with(path, |w| {
        use npyz::WriterBuilder;
        let mut writer = npyz::WriteOptions::new()
            .dtype(npyz::DType::Plain("<f4".parse().unwrap()))
            .shape(&shape64)
            .writer(w)
            .begin_nd()?;
        writer.extend(data.iter().copied())?;
        writer.finish()?;
        Ok(())
    })
}

/// Where the data of an `.npy` file starts, its header length checked against the file.
fn header_end(b: &[u8]) -> Result<usize> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        bail!("missing the \\x93NUMPY magic");
    }
    let (len, at) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => bail!("format version {v} is not supported"),
    };
    if len > b.len() - at {
        bail!(
            "the header claims {len} bytes, only {} follow",
            b.len() - at
        );
    }
    Ok(at + len)
}

/// Read a float32 (`<f4`) C-order array; other dtypes and Fortran order are refused.
pub fn read(path: &Path) -> Result<Array> {
    let what = path.display();
    let bytes = std::fs::read(path).with_context(|| format!("{what}: cannot read"))?;
    // npyz allocates the header length it reads before looking (found by tests/fuzz.rs).
    let data_start =
        header_end(&bytes).with_context(|| format!("{what}: not a valid .npy file"))?;
    let npy =
        npyz::NpyFile::new(&bytes[..]).with_context(|| format!("{what}: not a valid .npy file"))?;
    if npy.order() != npyz::Order::C {
        bail!("{what}: Fortran-order arrays are not supported; save in C order");
    }
    let dtype = npy.dtype();
    let ok = matches!(&dtype, npyz::DType::Plain(t) if t.to_string() == "<f4");
    if !ok {
        bail!(
            "{what}: expected little-endian float32 (<f4), found {}",
            dtype.descr()
        );
    }
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|n| {
            n.checked_mul(4)
                .is_some_and(|b| b <= bytes.len() - data_start)
        })
        .with_context(|| {
            format!(
                "{what}: shape {shape:?} needs more data than the {} bytes after the header",
                bytes.len() - data_start
            )
        })?;
    let data: Vec<f32> = npy
        .into_vec()
        .with_context(|| format!("{what}: truncated or corrupt data"))?;
    if data.len() != n {
        bail!(
            "{what}: holds {} values, shape {shape:?} needs {n}",
            data.len()
        );
    }
    Ok(Array { shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_refusals() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        write(&p, &[2, 3, 4], &data).unwrap();
        let a = read(&p).unwrap();
        assert_eq!(a.shape, vec![2, 3, 4]);
        assert_eq!(a.data, data);
        // Truncated file.
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 7]).unwrap();
        assert!(read(&p).is_err());
        // Not npy at all.
        std::fs::write(&p, b"hello").unwrap();
        let e = format!("{:#}", read(&p).unwrap_err());
        assert!(e.contains("a.npy"), "{e}");
        // Shape mismatch on write leaves nothing behind.
        let q = dir.path().join("b.npy");
        assert!(write(&q, &[5], &data).is_err());
        assert!(!q.exists());
    }
}
