//! Losses with their gradients (`shaders/loss.wgsl`): softmax cross-entropy with class weights
//! and an ignore label (PyTorch's weighted mean), and L1 with a mask (mean over the mask).

use super::reduce::sum;
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups};
use anyhow::{bail, Result};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    count: u32,
    c: u32,
    plane: u32,
    ignore: u32,
    mask_channels: u32,
    _p: [u32; 3],
}

/// A loss value (on the GPU, read it with [`Loss::value`]) and the gradient of the loss with
/// respect to the prediction.
pub struct Loss {
    /// (sum of terms, normaliser): the loss is their ratio.
    pub totals: Tensor,
    pub grad: Tensor,
}

impl Loss {
    pub fn value(&self, ctx: &GpuContext) -> Result<f32> {
        let t = self.totals.read(ctx)?;
        Ok(if t[1] > 0.0 { t[0] / t[1] } else { 0.0 })
    }
}

/// (sum of loss terms, sum of normaliser terms) in one tensor.
fn totals(ctx: &GpuContext, terms: &Tensor, norms: &Tensor) -> Result<Tensor> {
    let t = Tensor::empty(ctx, &[2])?;
    let (a, b) = (Tensor::empty(ctx, &[1])?, Tensor::empty(ctx, &[1])?);
    sum(ctx, terms, None, &a, 1.0, false)?;
    sum(ctx, norms, None, &b, 1.0, false)?;
    super::concat::join(ctx, &[&a, &b], &t)?;
    Ok(t)
}

/// Cross-entropy of logits `z` (N, C, ...) against labels (N, ...) stored as f32, with class
/// `weights` (C); positions labelled `ignore` (or >= C) do not count.
pub fn cross_entropy(
    ctx: &GpuContext,
    z: &Tensor,
    labels: &Tensor,
    weights: &Tensor,
    ignore: u32,
) -> Result<Loss> {
    if z.shape.len() < 2 {
        bail!("cross-entropy needs (N, C, ...) logits, got {:?}", z.shape);
    }
    let (n, c) = (z.shape[0], z.shape[1]);
    let plane: usize = z.shape[2..].iter().product();
    let mut want = vec![n];
    want.extend_from_slice(&z.shape[2..]);
    if labels.shape != want || weights.numel() != c {
        bail!(
            "cross-entropy: labels {:?} / weights {:?} do not fit logits {:?}",
            labels.shape,
            weights.shape,
            z.shape
        );
    }
    let p = Params {
        count: (n * plane) as u32,
        c: c as u32,
        plane: plane as u32,
        ignore,
        ..Default::default()
    };
    let terms = Tensor::empty(ctx, &[n * plane])?;
    let norms = Tensor::empty(ctx, &[n * plane])?;
    ctx.dispatch(
        "loss",
        "ce_terms",
        &p,
        &[
            at(1, z),
            at(2, labels),
            at(3, weights),
            at(4, &terms),
            at(6, &norms),
        ],
        groups(n * plane),
    )?;
    let totals = totals(ctx, &terms, &norms)?;
    let grad = Tensor::empty(ctx, &z.shape)?;
    ctx.dispatch(
        "loss",
        "ce_backward",
        &p,
        &[
            at(1, z),
            at(2, labels),
            at(3, weights),
            at(4, &grad),
            at(5, &totals),
        ],
        groups(n * plane),
    )?;
    Ok(Loss { totals, grad })
}

/// Masked L1: `sum |a - b| m / sum m` with `m` (N, 1 or C, ...) broadcast over channels.
pub fn l1_masked(ctx: &GpuContext, a: &Tensor, b: &Tensor, mask: &Tensor) -> Result<Loss> {
    let (n, c, e) = a.ncdhw()?;
    let (mn, mc, me) = mask.ncdhw()?;
    if b.shape != a.shape || mn != n || me != e || (mc != 1 && mc != c) {
        bail!(
            "L1 loss: {:?}, {:?} and mask {:?} do not fit",
            a.shape,
            b.shape,
            mask.shape
        );
    }
    let count = a.numel();
    let p = Params {
        count: count as u32,
        c: c as u32,
        plane: e.iter().product::<usize>() as u32,
        mask_channels: mc as u32,
        ..Default::default()
    };
    let terms = Tensor::empty(ctx, &[count])?;
    let norms = Tensor::empty(ctx, &[count])?;
    ctx.dispatch(
        "loss",
        "l1_terms",
        &p,
        &[
            at(1, a),
            at(2, b),
            at(3, mask),
            at(4, &terms),
            at(6, &norms),
        ],
        groups(count),
    )?;
    let totals = totals(ctx, &terms, &norms)?;
    let grad = Tensor::empty(ctx, &a.shape)?;
    ctx.dispatch(
        "loss",
        "l1_backward",
        &p,
        &[
            at(1, a),
            at(2, b),
            at(3, mask),
            at(4, &grad),
            at(5, &totals),
        ],
        groups(count),
    )?;
    Ok(Loss { totals, grad })
}
