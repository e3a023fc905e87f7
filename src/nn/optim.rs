//! Adam / AdamW with global-norm gradient clipping, as kernels (`shaders/optim.wgsl`): the
//! squared norm is summed on the GPU and the clip factor never leaves it.

use super::param::Param;
use super::reduce::sum;
use super::tape::Grads;
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::optim::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
use anyhow::{bail, Result};
use std::collections::HashMap;

/// Adam's settings; `decoupled` makes it AdamW. `max_norm` > 0 clips the global gradient norm.
#[derive(Debug)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub decoupled: bool,
    pub max_norm: f32,
    /// Steps taken.
    pub t: u32,
    /// First and second moments per parameter name, made on a parameter's first step.
    pub state: HashMap<String, (Tensor, Tensor)>,
}

impl Default for Adam {
    fn default() -> Self {
        Adam {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
            max_norm: 0.0,
            t: 0,
            state: HashMap::new(),
        }
    }
}

impl Adam {
    /// The same settings and step count, without moments.
    pub fn settings(&self) -> Adam {
        Adam {
            state: HashMap::new(),
            ..*self
        }
    }

    pub fn adamw(lr: f32, weight_decay: f32) -> Self {
        Adam {
            lr,
            weight_decay,
            decoupled: true,
            ..Default::default()
        }
    }

    /// One step over `params` with their gradients in `grads` (a parameter without a gradient
    /// is left as it is); returns the gradient norm tensor [sum of squares, clip factor], left
    /// on the GPU.
    pub fn step(&mut self, ctx: &GpuContext, params: &[&Param], grads: &Grads) -> Result<Tensor> {
        self.t += 1;
        let live: Vec<(&Param, &Tensor)> = params
            .iter()
            .filter_map(|p| grads.param(p).map(|g| (*p, g)))
            .collect();
        // [sum of squared gradients, clip factor]; the sums add onto element 0
        let clip = Tensor::zeros(ctx, &[2])?;
        if self.max_norm > 0.0 {
            for (_, g) in &live {
                sum(ctx, g, Some(g), &clip, 1.0, true)?;
            }
        }
        let base = Params {
            decoupled: self.decoupled as u32,
            lr: self.lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
            bias1: 1.0 - self.beta1.powi(self.t as i32),
            bias2: 1.0 - self.beta2.powi(self.t as i32),
            max_norm: self.max_norm,
            ..Default::default()
        };
        ctx.dispatch(
            kernels::optim::CLIP_SCALE,
            &base,
            &[at(5, &clip)],
            Groups::Grid([1, 1, 1]),
        )?;
        for (p, g) in live {
            if g.shape != p.value.shape {
                bail!("{}: gradient of shape {:?}", p.name, g.shape);
            }
            if !self.state.contains_key(&p.name) {
                let z = || Tensor::zeros(ctx, p.shape());
                self.state.insert(p.name.clone(), (z()?, z()?));
            }
            let (m, v) = &self.state[&p.name];
            let q = Params {
                count: p.numel() as u32,
                ..base
            };
            ctx.dispatch(
                kernels::optim::ADAM,
                &q,
                &[at(1, &*p.value), at(2, g), at(3, m), at(4, v), at(5, &clip)],
                groups(p.numel()),
            )?;
        }
        Ok(clip)
    }
}
