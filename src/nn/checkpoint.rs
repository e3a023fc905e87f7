//! Checkpoints as safetensors files: every parameter and buffer of a [`Module`] under its
//! stable name (f32, its shape), optionally Adam's moments as `<name>.adam_m` / `<name>.adam_v`
//! with the step count, and string metadata (which net, which size, ...). Written atomically
//! (temporary file, fsync, rename), so a crash mid-write leaves the previous checkpoint whole.
//! Loading checks the expected metadata first (a checkpoint of another net or size is refused
//! naming both), then names and shapes, listing every mismatch.

use super::module::{Item, Module};
use super::optim::Adam;
use super::tensor::Tensor;
use crate::formats::tensors::{self, Array};
use crate::gpu::GpuContext;
use anyhow::{bail, Context, Result};
use safetensors::tensor::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

/// Every tensor a module saves: (name, tensor), parameters then buffers in visit order.
fn tensors(net: &dyn Module) -> Vec<(String, &Tensor)> {
    let mut v = Vec::new();
    net.visit(&mut |i| match i {
        Item::Param(p) => v.push((p.name.clone(), &*p.value)),
        Item::Buffer(b) => v.push((b.name.clone(), &b.value)),
        Item::Mode(_) => {}
    });
    v
}

/// Save `net` (and the optimiser state when `adam` is given) to `path` with `meta`.
pub fn save(
    ctx: &GpuContext,
    path: &Path,
    net: &dyn Module,
    meta: &[(&str, &str)],
    adam: Option<&Adam>,
) -> Result<()> {
    let mut blobs: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    let mut seen = HashSet::new();
    let mut push = |name: String, t: &Tensor| -> Result<()> {
        if !seen.insert(name.clone()) {
            bail!("two tensors are both named {name:?}");
        }
        blobs.push((name, t.shape.clone(), t.read(ctx)?));
        Ok(())
    };
    for (name, t) in tensors(net) {
        if let Some((m, v)) = adam.and_then(|a| a.state.get(&name)) {
            push(format!("{name}.adam_m"), m)?;
            push(format!("{name}.adam_v"), v)?;
        }
        push(name, t)?;
    }
    let arrays: Vec<(&str, Vec<usize>, Array)> = blobs
        .iter()
        .map(|(n, s, v)| (n.as_str(), s.clone(), Array::F32(v)))
        .collect();
    let mut md: Vec<(&str, String)> = meta.iter().map(|(k, v)| (*k, v.to_string())).collect();
    md.push(("format", "cssc".into()));
    if let Some(a) = adam {
        md.push(("adam_t", a.t.to_string()));
    }
    tensors::write(path, &arrays, &md)
}

/// The metadata of a checkpoint file.
pub fn metadata(path: &Path) -> Result<HashMap<String, String>> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("{}: cannot read checkpoint", path.display()))?;
    let (_, m) = SafeTensors::read_metadata(&bytes)
        .with_context(|| format!("{}: not a safetensors file", path.display()))?;
    Ok(m.metadata().clone().unwrap_or_default())
}

/// Load `path` into `net` (and the optimiser state into `adam` when given and present).
/// `expect` metadata must match; every tensor of the net must be in the file with its
/// shape, and the file may hold nothing else. Returns the file's metadata.
pub fn load(
    ctx: &GpuContext,
    path: &Path,
    net: &dyn Module,
    expect: &[(&str, &str)],
    adam: Option<&mut Adam>,
) -> Result<HashMap<String, String>> {
    let what = path.display();
    let bytes = std::fs::read(path).with_context(|| format!("{what}: cannot read checkpoint"))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{what}: not a safetensors file"))?;
    let (_, m) = SafeTensors::read_metadata(&bytes)?;
    let meta = m.metadata().clone().unwrap_or_default();
    for (k, v) in expect {
        match meta.get(*k) {
            Some(got) if got == v => {}
            got => bail!(
                "{what}: a checkpoint of {k} {}, expected {k} {v}",
                got.map_or("(none)".to_string(), |g| format!("{g:?}"))
            ),
        }
    }
    let mut problems = Vec::new();
    let names: BTreeMap<String, ()> = st.names().into_iter().map(|n| (n.clone(), ())).collect();
    let mut used = HashSet::new();
    let list = tensors(net);
    for (name, t) in &list {
        match st.tensor(name) {
            Ok(f) if f.dtype() != Dtype::F32 => {
                problems.push(format!("{name}: stored as {:?}, expected F32", f.dtype()))
            }
            Ok(f) if f.shape() != t.shape => problems.push(format!(
                "{name}: shape {:?} in the file, the model has {:?}",
                f.shape(),
                t.shape
            )),
            Ok(_) => {}
            Err(_) => problems.push(format!("{name}: missing from the file")),
        }
        used.insert(name.clone());
        used.insert(format!("{name}.adam_m"));
        used.insert(format!("{name}.adam_v"));
    }
    for n in names.keys().filter(|n| !used.contains(*n)) {
        problems.push(format!("{n}: in the file but not in the model"));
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
    for (name, t) in &list {
        t.write(ctx, &f32s(name)?)?;
    }
    if let Some(a) = adam {
        for (name, t) in &list {
            let (m, v) = (format!("{name}.adam_m"), format!("{name}.adam_v"));
            if names.contains_key(&m) && names.contains_key(&v) {
                a.state.insert(
                    name.clone(),
                    (
                        Tensor::from_slice(ctx, &t.shape, &f32s(&m)?)?,
                        Tensor::from_slice(ctx, &t.shape, &f32s(&v)?)?,
                    ),
                );
            }
        }
        if let Some(t) = meta.get("adam_t") {
            a.t = t
                .parse()
                .with_context(|| format!("{what}: bad adam_t {t:?}"))?;
        }
    }
    Ok(meta)
}
