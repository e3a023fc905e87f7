//! Losses with their gradients (`shaders/loss.wgsl`): softmax cross-entropy with class weights
//! and an ignore label (PyTorch's weighted mean); masked L1, MSE and smooth L1 (means over the
//! mask); total variation over a mask (the partial-conv inpainting loss); and their tape ops,
//! which give a one-element loss. Per-position terms are summed on the GPU and the gradient is
//! scaled by the totals there too, so nothing returns to the host until a loss is read.

use super::broadcast::{binary, BinOp};
use super::concat::join;
use super::reduce::sum;
use super::softmax::{log_softmax, softmax};
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels::loss::Params;
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
use anyhow::{bail, Result};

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

    /// The loss as a one-element tensor (computed on the GPU).
    pub fn scalar(&self, ctx: &GpuContext) -> Result<Tensor> {
        let out = Tensor::empty(ctx, &[1])?;
        ctx.dispatch(
            kernels::loss::RATIO,
            &Params::default(),
            &[at(4, &out), at(5, &self.totals)],
            Groups::Grid([1, 1, 1]),
        )?;
        Ok(out)
    }

    /// On the tape: the scalar loss of `pred`, whose backward pass scales the gradient by the
    /// incoming one.
    fn record(self, t: &Tape, pred: &Var) -> Result<Var> {
        let value = self.scalar(t.ctx())?;
        let grad = self.grad;
        Ok(t.record(&[pred], value, move |ctx, dy| {
            Ok(vec![Some(binary(ctx, BinOp::Mul, &grad, dy)?)])
        }))
    }
}

/// (sum of loss terms, sum of normaliser terms) in one tensor.
fn totals(ctx: &GpuContext, terms: &Tensor, norms: &Tensor) -> Result<Tensor> {
    let t = Tensor::empty(ctx, &[2])?;
    let (a, b) = (Tensor::empty(ctx, &[1])?, Tensor::empty(ctx, &[1])?);
    sum(ctx, terms, None, &a, 1.0, false)?;
    sum(ctx, norms, None, &b, 1.0, false)?;
    join(ctx, &[&a, &b], &t)?;
    Ok(t)
}

/// Terms, totals and gradient of one loss family: `terms` and `backward` entries over `count`
/// invocations, `grad_shape` the prediction's.
fn run(
    ctx: &GpuContext,
    entries: (Kernel, Kernel),
    p: &Params,
    inputs: [&Tensor; 3],
    grad_shape: &[usize],
) -> Result<Loss> {
    let count = p.count as usize;
    let terms = Tensor::empty(ctx, &[count])?;
    let norms = Tensor::empty(ctx, &[count])?;
    let [a, b, w] = inputs;
    ctx.dispatch(
        entries.0,
        p,
        &[at(1, a), at(2, b), at(3, w), at(4, &terms), at(6, &norms)],
        groups(count),
    )?;
    let totals = totals(ctx, &terms, &norms)?;
    let grad = Tensor::empty(ctx, grad_shape)?;
    ctx.dispatch(
        entries.1,
        p,
        &[at(1, a), at(2, b), at(3, w), at(4, &grad), at(5, &totals)],
        groups(count),
    )?;
    Ok(Loss { totals, grad })
}

/// Cross-entropy of logits `z` (N, C, ...) against labels (N, ...) stored as f32, with class
/// `weights` (C); positions labelled `ignore` (or >= C) do not count.
pub fn cross_entropy_loss(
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
    run(
        ctx,
        (kernels::loss::CE_TERMS, kernels::loss::CE_BACKWARD),
        &p,
        [z, labels, weights],
        &z.shape,
    )
}

/// A pointwise loss between a prediction and its target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pointwise {
    L1,
    Mse,
    /// Smooth L1 (Huber) with threshold `beta`.
    SmoothL1(f32),
}

/// `sum f(a - b) m / sum m` with `m` (N, 1 or C, ...) broadcast over channels.
pub fn pointwise_loss(
    ctx: &GpuContext,
    f: Pointwise,
    a: &Tensor,
    b: &Tensor,
    mask: &Tensor,
) -> Result<Loss> {
    let (n, c, e) = a.ncdhw()?;
    let (mn, mc, me) = mask.ncdhw()?;
    if b.shape != a.shape || mn != n || me != e || (mc != 1 && mc != c) {
        bail!(
            "loss: {:?}, {:?} and mask {:?} do not fit",
            a.shape,
            b.shape,
            mask.shape
        );
    }
    let (op, beta) = match f {
        Pointwise::L1 => (0, 0.0),
        Pointwise::Mse => (1, 0.0),
        Pointwise::SmoothL1(beta) => {
            if !(beta > 0.0) {
                bail!("smooth L1 needs a positive beta, got {beta}");
            }
            (2, beta)
        }
    };
    let p = Params {
        count: a.numel() as u32,
        c: c as u32,
        plane: e.iter().product::<usize>() as u32,
        mask_channels: mc as u32,
        op,
        beta,
        ..Default::default()
    };
    run(
        ctx,
        (kernels::loss::POINT_TERMS, kernels::loss::POINT_BACKWARD),
        &p,
        [a, b, mask],
        &a.shape,
    )
}

/// Masked L1: `sum |a - b| m / sum m`.
pub fn l1_masked(ctx: &GpuContext, a: &Tensor, b: &Tensor, mask: &Tensor) -> Result<Loss> {
    pointwise_loss(ctx, Pointwise::L1, a, b, mask)
}

/// Total variation of `x` (N, C, H, W) over the pixels where `mask` (N, 1, H, W) is set:
/// horizontal and vertical neighbour differences from each masked pixel, over the mask's
/// count times the channels.
pub fn tv_loss(ctx: &GpuContext, x: &Tensor, mask: &Tensor) -> Result<Loss> {
    let (n, c, [d, h, w]) = x.ncdhw()?;
    if d != 1 || x.shape.len() != 4 || mask.shape != [n, 1, h, w] {
        bail!(
            "total variation takes (N, C, H, W) and a mask (N, 1, H, W), got {:?} and {:?}",
            x.shape,
            mask.shape
        );
    }
    let p = Params {
        count: x.numel() as u32,
        c: c as u32,
        plane: (h * w) as u32,
        width: w as u32,
        ..Default::default()
    };
    run(
        ctx,
        (kernels::loss::TV_TERMS, kernels::loss::TV_BACKWARD),
        &p,
        [x, x, mask],
        &x.shape,
    )
}

/// Cross-entropy on the tape (labels and weights are constants).
pub fn cross_entropy(
    t: &Tape,
    z: &Var,
    labels: &Tensor,
    weights: &Tensor,
    ignore: u32,
) -> Result<Var> {
    cross_entropy_loss(t.ctx(), z, labels, weights, ignore)?.record(t, z)
}

/// A masked pointwise loss on the tape (target and mask are constants).
pub fn pointwise(t: &Tape, f: Pointwise, a: &Var, b: &Tensor, mask: &Tensor) -> Result<Var> {
    pointwise_loss(t.ctx(), f, a, b, mask)?.record(t, a)
}

/// Total variation over a mask on the tape.
pub fn tv(t: &Tape, x: &Var, mask: &Tensor) -> Result<Var> {
    tv_loss(t.ctx(), x, mask)?.record(t, x)
}

/// Mean entropy `-sum_k p_k log p_k` of the distributions `softmax(logits)` along `axis`
/// (the policy's exploration bonus), on the tape.
pub fn entropy(t: &Tape, logits: &Var, axis: usize) -> Result<Var> {
    let p = softmax(t, logits, axis)?;
    let lp = log_softmax(t, logits, axis)?;
    let plogp = super::broadcast::mul(t, &p, &lp)?;
    let rows = logits.numel() / logits.shape[axis];
    super::reduce::sum_scaled(t, &plogp, -1.0 / rows as f32)
}
