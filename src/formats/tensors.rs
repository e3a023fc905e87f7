//! Named f32 / u8 arrays in one safetensors file with string metadata: the one safetensors
//! writer (checkpoints, training caches, agent states), written atomically (a crash leaves the
//! previous file or none), and its reader.

use crate::atomic;
use anyhow::{bail, Context, Result};
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::collections::HashMap;
use std::path::Path;

/// One array to store.
pub enum Array<'a> {
    F32(&'a [f32]),
    U8(&'a [u8]),
}

/// Write `arrays` (name, shape, data) and `meta` to `path`.
pub fn write<N: AsRef<str>>(
    path: &Path,
    arrays: &[(N, Vec<usize>, Array)],
    meta: &[(&str, String)],
) -> Result<()> {
    let views = arrays
        .iter()
        .map(|(name, shape, a)| {
            let (dtype, bytes): (Dtype, &[u8]) = match a {
                Array::F32(v) => (Dtype::F32, bytemuck::cast_slice(v)),
                Array::U8(v) => (Dtype::U8, v),
            };
            Ok((
                name.as_ref().to_string(),
                TensorView::new(dtype, shape.clone(), bytes)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let md: HashMap<String, String> = meta
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    let bytes = safetensors::serialize(views, &Some(md))?;
    atomic::write(path, &bytes)
}

/// A cache file read into memory.
pub struct Stored {
    bytes: Vec<u8>,
    what: String,
}

impl Stored {
    pub fn read(path: &Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
        SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{}: not a safetensors file", path.display()))?;
        Ok(Stored {
            bytes,
            what: path.display().to_string(),
        })
    }

    fn tensor(&self, name: &str, dtype: Dtype) -> Result<(Vec<usize>, &[u8])> {
        let st = SafeTensors::deserialize(&self.bytes)?;
        let t = st
            .tensor(name)
            .with_context(|| format!("{}: no array {name:?}", self.what))?;
        if t.dtype() != dtype {
            bail!(
                "{}: {name} is {:?}, expected {dtype:?}",
                self.what,
                t.dtype()
            );
        }
        let shape = t.shape().to_vec();
        // the data lies inside self.bytes; find it by its address
        let data = t.data();
        let start = data.as_ptr() as usize - self.bytes.as_ptr() as usize;
        Ok((shape, &self.bytes[start..start + data.len()]))
    }

    pub fn f32(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        let (s, b) = self.tensor(name, Dtype::F32)?;
        Ok((s, bytemuck::pod_collect_to_vec(b)))
    }

    pub fn u8(&self, name: &str) -> Result<(Vec<usize>, Vec<u8>)> {
        let (s, b) = self.tensor(name, Dtype::U8)?;
        Ok((s, b.to_vec()))
    }

    pub fn meta(&self) -> Result<HashMap<String, String>> {
        let (_, m) = SafeTensors::read_metadata(&self.bytes)?;
        Ok(m.metadata().clone().unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_and_metadata_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.safetensors");
        let f = [1.5f32, -2.0, 3.25];
        let u = [7u8, 0, 255, 1];
        write(
            &p,
            &[
                ("f", vec![3], Array::F32(&f)),
                ("u", vec![2, 2], Array::U8(&u)),
            ],
            &[("k", "v".into())],
        )
        .unwrap();
        let s = Stored::read(&p).unwrap();
        assert_eq!(s.f32("f").unwrap(), (vec![3], f.to_vec()));
        assert_eq!(s.u8("u").unwrap(), (vec![2, 2], u.to_vec()));
        assert_eq!(s.meta().unwrap()["k"], "v");
        assert!(s.u8("f").is_err());
        assert!(s.f32("missing").is_err());
    }
}
