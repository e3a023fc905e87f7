//! A trainable parameter: its value, gradient (accumulated by the backward passes) and the
//! optimiser's moment estimates, under a stable name used by checkpoints.

use super::elementwise::fill;
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::Result;

pub struct Param {
    pub name: String,
    pub value: Tensor,
    pub grad: Tensor,
    /// Adam's first and second moments, made on the first step.
    pub state: Option<(Tensor, Tensor)>,
}

impl Param {
    pub fn new(
        ctx: &GpuContext,
        name: impl Into<String>,
        shape: &[usize],
        data: &[f32],
    ) -> Result<Param> {
        Ok(Param {
            name: name.into(),
            value: Tensor::from_slice(ctx, shape, data)?,
            grad: Tensor::zeros(ctx, shape)?,
            state: None,
        })
    }

    pub fn zero_grad(&self, ctx: &GpuContext) -> Result<()> {
        fill(ctx, &self.grad, 0.0)
    }

    pub fn ensure_state(&mut self, ctx: &GpuContext) -> Result<()> {
        if self.state.is_none() {
            self.state = Some((
                Tensor::zeros(ctx, &self.value.shape)?,
                Tensor::zeros(ctx, &self.value.shape)?,
            ));
        }
        Ok(())
    }

    pub fn shape(&self) -> &[usize] {
        &self.value.shape
    }
}
