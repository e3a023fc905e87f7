//! A trainable parameter: its value under a stable name (the checkpoint name) and an id that
//! keys its gradient in [`Grads`](super::tape::Grads) and its optimiser state.

use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::Result;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

static NEXT_UID: AtomicU64 = AtomicU64::new(1);

pub struct Param {
    pub uid: u64,
    pub name: String,
    /// Shared with the tapes that use it; the optimiser updates it in place on the GPU.
    pub value: Arc<Tensor>,
}

impl std::fmt::Debug for Param {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Param({}, {:?})", self.name, self.value.shape)
    }
}

impl Param {
    pub fn new(
        ctx: &GpuContext,
        name: impl Into<String>,
        shape: &[usize],
        data: &[f32],
    ) -> Result<Param> {
        Ok(Param {
            uid: NEXT_UID.fetch_add(1, Ordering::Relaxed),
            name: name.into(),
            value: Arc::new(Tensor::from_slice(ctx, shape, data)?),
        })
    }

    pub fn shape(&self) -> &[usize] {
        &self.value.shape
    }

    pub fn numel(&self) -> usize {
        self.value.numel()
    }
}
