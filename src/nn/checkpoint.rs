//! Checkpoints as safetensors files: every parameter under its stable name (f32, its shape),
//! optionally Adam's moments as `<name>.adam_m` / `<name>.adam_v` with the step count in the
//! metadata. Written atomically (temporary file, fsync, rename), so a crash mid-write leaves
//! the previous checkpoint whole. Loading checks names and shapes and lists every mismatch.

use super::optim::Adam;
use super::param::Param;
use super::tensor::Tensor;
use crate::atomic;
use crate::gpu::GpuContext;
use anyhow::{bail, Context, Result};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Save `params` (and the optimiser state when `adam` is given) to `path`.
pub fn save(ctx: &GpuContext, path: &Path, params: &[&Param], adam: Option<&Adam>) -> Result<()> {
    let mut blobs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for p in params {
        if !seen.insert(p.name.clone()) {
            bail!("two parameters are both named {:?}", p.name);
        }
        let mut push = |name: String, t: &Tensor| -> Result<()> {
            blobs.push((
                name,
                t.shape.clone(),
                bytemuck::cast_slice(&t.read(ctx)?).to_vec(),
            ));
            Ok(())
        };
        push(p.name.clone(), &p.value)?;
        if let (Some(_), Some((m, v))) = (adam, &p.state) {
            push(format!("{}.adam_m", p.name), m)?;
            push(format!("{}.adam_v", p.name), v)?;
        }
    }
    let views: Vec<(String, TensorView)> = blobs
        .iter()
        .map(|(n, s, b)| Ok((n.clone(), TensorView::new(Dtype::F32, s.clone(), b)?)))
        .collect::<Result<_>>()?;
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), "cssc".to_string());
    if let Some(a) = adam {
        meta.insert("adam_t".to_string(), a.t.to_string());
    }
    let bytes = safetensors::serialize(views, &Some(meta))?;
    atomic::write(path, &bytes)
}

/// Load `path` into `params` (and the optimiser state into `adam` when given and present).
/// Every parameter must be in the file with its shape; extra tensors are refused too.
pub fn load(
    ctx: &GpuContext,
    path: &Path,
    params: &mut [&mut Param],
    adam: Option<&mut Adam>,
) -> Result<()> {
    let what = path.display();
    let bytes = std::fs::read(path).with_context(|| format!("{what}: cannot read checkpoint"))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{what}: not a safetensors file"))?;
    let mut problems = Vec::new();
    let names: BTreeMap<String, ()> = st.names().into_iter().map(|n| (n.clone(), ())).collect();
    let mut used = std::collections::HashSet::new();
    for p in params.iter() {
        match st.tensor(&p.name) {
            Ok(t) if t.dtype() != Dtype::F32 => problems.push(format!(
                "{}: stored as {:?}, expected F32",
                p.name,
                t.dtype()
            )),
            Ok(t) if t.shape() != p.shape() => problems.push(format!(
                "{}: shape {:?} in the file, the model has {:?}",
                p.name,
                t.shape(),
                p.shape()
            )),
            Ok(_) => {}
            Err(_) => problems.push(format!("{}: missing from the file", p.name)),
        }
        used.insert(p.name.clone());
        used.insert(format!("{}.adam_m", p.name));
        used.insert(format!("{}.adam_v", p.name));
    }
    for n in names.keys() {
        if !used.contains(n) {
            problems.push(format!("{n}: in the file but not in the model"));
        }
    }
    if !problems.is_empty() {
        bail!(
            "{what}: checkpoint does not match the model:\n  {}",
            problems.join("\n  ")
        );
    }
    let f32s = |name: &str| -> Result<Vec<f32>> {
        Ok(bytemuck::pod_collect_to_vec(st.tensor(name)?.data()))
    };
    let with_state = adam.is_some();
    for p in params.iter_mut() {
        p.value.write(ctx, &f32s(&p.name)?)?;
        let (m, v) = (format!("{}.adam_m", p.name), format!("{}.adam_v", p.name));
        if with_state && names.contains_key(&m) && names.contains_key(&v) {
            p.state = Some((
                Tensor::from_slice(ctx, p.shape(), &f32s(&m)?)?,
                Tensor::from_slice(ctx, p.shape(), &f32s(&v)?)?,
            ));
        }
    }
    if let Some(a) = adam {
        let meta = st_metadata(&bytes)?;
        if let Some(t) = meta.get("adam_t") {
            a.t = t
                .parse()
                .with_context(|| format!("{what}: bad adam_t {t:?}"))?;
        }
    }
    Ok(())
}

fn st_metadata(bytes: &[u8]) -> Result<HashMap<String, String>> {
    let (_, meta) = SafeTensors::read_metadata(bytes)?;
    Ok(meta.metadata().clone().unwrap_or_default())
}
