//! The GPU tensor: f32, row-major with the batch dimension first (NCHW / NCDHW), in a storage
//! buffer from the context's pool (given back when dropped).

use crate::gpu::{Buffered, GpuBuffer, GpuContext};
use anyhow::{bail, Result};
use std::sync::Arc;

/// A view of a shape over a buffer; [`Tensor::view`] shares the buffer under another shape.
pub struct Tensor {
    buf: Arc<GpuBuffer>,
    pub shape: Vec<usize>,
}

impl Buffered for Tensor {
    fn gpu_buffer(&self) -> &wgpu::Buffer {
        &self.buf
    }
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor{:?}", self.shape)
    }
}

/// Number of elements of a shape.
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

impl Tensor {
    /// A tensor with undefined contents.
    pub fn empty(ctx: &GpuContext, shape: &[usize]) -> Result<Tensor> {
        let bytes = (numel(shape).max(1) * 4) as u64;
        if bytes > ctx.max_binding() {
            bail!(
                "tensor {shape:?} needs {bytes} bytes, more than one storage binding holds here ({} bytes)",
                ctx.max_binding()
            );
        }
        Ok(Tensor {
            buf: Arc::new(ctx.scratch(bytes)),
            shape: shape.to_vec(),
        })
    }

    /// A tensor of zeros.
    pub fn zeros(ctx: &GpuContext, shape: &[usize]) -> Result<Tensor> {
        let t = Self::empty(ctx, shape)?;
        ctx.clear(t.buffer());
        Ok(t)
    }

    /// A tensor holding `data` (its length must match the shape).
    pub fn from_slice(ctx: &GpuContext, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        if data.len() != numel(shape) {
            bail!(
                "{} values do not fill a tensor of shape {shape:?}",
                data.len()
            );
        }
        let t = Self::empty(ctx, shape)?;
        ctx.write(t.buffer(), 0, data);
        Ok(t)
    }

    /// A tensor filled with `value`.
    pub fn full(ctx: &GpuContext, shape: &[usize], value: f32) -> Result<Tensor> {
        Self::from_slice(ctx, shape, &vec![value; numel(shape)])
    }

    /// Copy the contents back to the host.
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<f32>> {
        ctx.read(self.buffer(), self.numel())
    }

    /// Overwrite the contents from the host.
    pub fn write(&self, ctx: &GpuContext, data: &[f32]) -> Result<()> {
        if data.len() != self.numel() {
            bail!(
                "{} values do not fill a tensor of shape {:?}",
                data.len(),
                self.shape
            );
        }
        ctx.write(self.buffer(), 0, data);
        Ok(())
    }

    /// A copy in a new buffer.
    pub fn duplicate(&self, ctx: &GpuContext) -> Result<Tensor> {
        let t = Self::empty(ctx, &self.shape)?;
        ctx.copy(self.buffer(), 0, t.buffer(), 0, (self.numel() * 4) as u64);
        Ok(t)
    }

    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buf
    }

    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }

    /// The same data under another shape with as many elements.
    pub fn reshape(mut self, shape: &[usize]) -> Result<Tensor> {
        if numel(shape) != self.numel() {
            bail!("cannot reshape {:?} to {shape:?}", self.shape);
        }
        self.shape = shape.to_vec();
        Ok(self)
    }

    /// The same buffer under another shape with as many elements (no copy). Writes through
    /// either alias the other: the tape only makes views of values it never writes again.
    pub fn view(&self, shape: &[usize]) -> Result<Tensor> {
        if numel(shape) != self.numel() {
            bail!("cannot view {:?} as {shape:?}", self.shape);
        }
        Ok(Tensor {
            buf: self.buf.clone(),
            shape: shape.to_vec(),
        })
    }

    /// Batch, channels and the spatial extent as (D, H, W) for 4-D (D = 1) and 5-D tensors.
    pub fn ncdhw(&self) -> Result<(usize, usize, [usize; 3])> {
        match self.shape[..] {
            [n, c, h, w] => Ok((n, c, [1, h, w])),
            [n, c, d, h, w] => Ok((n, c, [d, h, w])),
            _ => bail!(
                "expected an NCHW or NCDHW tensor, got shape {:?}",
                self.shape
            ),
        }
    }
}
