//! Channel concatenation and its inverse as buffer copies (no kernel): for NC... tensors the
//! channels of one batch item are contiguous, so each item is one copy per part.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};

/// Concatenate along the channel axis (dimension 1).
pub fn concat(ctx: &GpuContext, parts: &[&Tensor]) -> Result<Tensor> {
    let Some(first) = parts.first() else {
        bail!("nothing to concatenate")
    };
    if first.shape.len() < 2 {
        bail!(
            "channel concatenation needs (N, C, ...) tensors, got {:?}",
            first.shape
        );
    }
    let (n, rest) = (first.shape[0], &first.shape[2..]);
    for t in parts {
        if t.shape.len() != first.shape.len() || t.shape[0] != n || &t.shape[2..] != rest {
            bail!(
                "cannot concatenate {:?} with {:?} along channels",
                t.shape,
                first.shape
            );
        }
    }
    let plane: usize = rest.iter().product();
    let total: usize = parts.iter().map(|t| t.shape[1]).sum();
    let mut shape = first.shape.clone();
    shape[1] = total;
    let out = Tensor::empty(ctx, &shape)?;
    for b in 0..n {
        let mut c0 = 0;
        for t in parts {
            let c = t.shape[1];
            let bytes = (c * plane * 4) as u64;
            if bytes > 0 {
                ctx.copy(
                    t.buffer(),
                    (b * c * plane * 4) as u64,
                    out.buffer(),
                    ((b * total + c0) * plane * 4) as u64,
                    bytes,
                );
            }
            c0 += c;
        }
    }
    Ok(out)
}

/// Split along the channel axis into parts of `channels` each (the backward of [`concat`]).
pub fn split(ctx: &GpuContext, x: &Tensor, channels: &[usize]) -> Result<Vec<Tensor>> {
    if x.shape.len() < 2 || channels.iter().sum::<usize>() != x.shape[1] {
        bail!(
            "cannot split {:?} into channel groups {channels:?}",
            x.shape
        );
    }
    let (n, total) = (x.shape[0], x.shape[1]);
    let plane: usize = x.shape[2..].iter().product();
    let mut out = Vec::new();
    let mut c0 = 0;
    for &c in channels {
        let mut shape = x.shape.clone();
        shape[1] = c;
        let t = Tensor::empty(ctx, &shape)?;
        for b in 0..n {
            let bytes = (c * plane * 4) as u64;
            if bytes > 0 {
                ctx.copy(
                    x.buffer(),
                    ((b * total + c0) * plane * 4) as u64,
                    t.buffer(),
                    (b * c * plane * 4) as u64,
                    bytes,
                );
            }
        }
        c0 += c;
        out.push(t);
    }
    Ok(out)
}

/// `out` = the parts' elements one after the other.
pub fn join(ctx: &GpuContext, parts: &[&Tensor], out: &Tensor) -> Result<()> {
    if parts.iter().map(|t| t.numel()).sum::<usize>() != out.numel() {
        bail!("parts do not fill a tensor of shape {:?}", out.shape);
    }
    let mut at = 0u64;
    for t in parts {
        let bytes = (t.numel() * 4) as u64;
        if bytes > 0 {
            ctx.copy(t.buffer(), 0, out.buffer(), at, bytes);
        }
        at += bytes;
    }
    Ok(())
}

/// Channel concatenation on the tape.
pub fn cat(t: &Tape, parts: &[&Var]) -> Result<Var> {
    let ts: Vec<&Tensor> = parts.iter().map(|v| &***v).collect();
    let y = concat(t.ctx(), &ts)?;
    let channels: Vec<usize> = parts.iter().map(|v| v.shape[1]).collect();
    Ok(t.record(parts, y, move |ctx, dy| {
        Ok(split(ctx, dy, &channels)?.into_iter().map(Some).collect())
    }))
}

/// Split along channels into parts of `channels` each, on the tape.
pub fn split_channels(t: &Tape, x: &Var, channels: &[usize]) -> Result<Vec<Var>> {
    let parts = split(t.ctx(), x, channels)?;
    let mut out = Vec::with_capacity(parts.len());
    for (k, p) in parts.into_iter().enumerate() {
        let (channels, shape) = (channels.to_vec(), x.shape.clone());
        out.push(t.record(&[x], p, move |ctx, dy| {
            // the gradient of one part: zeros elsewhere
            let zeros: Vec<Tensor> = channels
                .iter()
                .enumerate()
                .map(|(j, &c)| {
                    let mut s = shape.clone();
                    s[1] = c;
                    if j == k {
                        dy.duplicate(ctx)
                    } else {
                        Tensor::zeros(ctx, &s)
                    }
                })
                .collect::<Result<_>>()?;
            let refs: Vec<&Tensor> = zeros.iter().collect();
            Ok(vec![Some(concat(ctx, &refs)?)])
        }));
    }
    Ok(out)
}

/// The same values under another shape (a view, no copy), on the tape.
pub fn reshape(t: &Tape, x: &Var, shape: &[usize]) -> Result<Var> {
    let y = x.view(shape)?;
    let back = x.shape.clone();
    Ok(t.record(&[x], y, move |_, dy| Ok(vec![Some(dy.view(&back)?)])))
}
