//! Parameters on the host: the A3C workers' shared (global) net with its Adam moments, and
//! the copies they move between the host and a worker's device.
//!
//! Values and moments are f32 (what the files hold, so a resumed run continues bit for bit);
//! one step computes in f64 through the crate's Adam reference ([`optim_cpu::adam_step`]),
//! with the global gradient norm clipped to `max_norm`.

use crate::formats::tensors::{Array, Stored};
use crate::gpu::GpuContext;
use crate::nn::module::Module;
use crate::nn::optim::Adam;
use crate::nn::optim_cpu;
use anyhow::{bail, Result};

/// A net's parameter values, in the net's order.
#[derive(Clone, Debug, PartialEq)]
pub struct HostParams {
    pub names: Vec<String>,
    pub shapes: Vec<Vec<usize>>,
    pub values: Vec<Vec<f32>>,
}

impl HostParams {
    /// Read `net`'s parameters.
    pub fn read(ctx: &GpuContext, net: &dyn Module) -> Result<Self> {
        let ps = net.params();
        Ok(HostParams {
            names: ps.iter().map(|p| p.name.clone()).collect(),
            shapes: ps.iter().map(|p| p.shape().to_vec()).collect(),
            values: ps
                .iter()
                .map(|p| p.value.read(ctx))
                .collect::<Result<_>>()?,
        })
    }

    /// Write these values into `net` (built with the same structure).
    pub fn write(&self, ctx: &GpuContext, net: &dyn Module) -> Result<()> {
        let ps = net.params();
        if ps.len() != self.names.len() {
            bail!(
                "{} parameters do not fit a net of {}",
                self.names.len(),
                ps.len()
            );
        }
        for (p, (name, v)) in ps.iter().zip(self.names.iter().zip(&self.values)) {
            if &p.name != name || p.numel() != v.len() {
                bail!("parameter {name} does not fit {}", p.name);
            }
            p.value.write(ctx, v)?;
        }
        Ok(())
    }

    /// Arrays named `prefix.<param>` for a file.
    pub fn arrays<'a>(&'a self, prefix: &str) -> Vec<(String, Vec<usize>, Array<'a>)> {
        self.names
            .iter()
            .zip(&self.shapes)
            .zip(&self.values)
            .map(|((n, s), v)| (format!("{prefix}.{n}"), s.clone(), Array::F32(v)))
            .collect()
    }

    /// The same parameters with the values `prefix.<param>` of `st`.
    pub fn from_stored(&self, st: &Stored, prefix: &str) -> Result<Self> {
        let mut out = self.clone();
        for (n, v) in out.names.iter().zip(out.values.iter_mut()) {
            let got = st.f32(&format!("{prefix}.{n}"))?.1;
            if got.len() != v.len() {
                bail!(
                    "{prefix}.{n}: {} values, the net has {}",
                    got.len(),
                    v.len()
                );
            }
            *v = got;
        }
        Ok(out)
    }

    pub fn zeros_like(&self) -> Self {
        let mut z = self.clone();
        for v in &mut z.values {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        z
    }
}

/// The global net of A3C: parameters and Adam's moments.
pub struct Global {
    pub params: HostParams,
    pub m: HostParams,
    pub v: HostParams,
    pub adam: Adam,
}

impl Global {
    pub fn new(params: HostParams, lr: f32, max_norm: f32) -> Self {
        Global {
            m: params.zeros_like(),
            v: params.zeros_like(),
            params,
            adam: Adam {
                lr,
                max_norm,
                ..Default::default()
            },
        }
    }

    /// One Adam step with a worker's gradients (in the parameters' order).
    pub fn apply(&mut self, grads: &[Vec<f32>]) -> Result<()> {
        if grads.len() != self.params.values.len() {
            bail!(
                "{} gradients for {} parameters",
                grads.len(),
                self.params.values.len()
            );
        }
        let norm = grads
            .iter()
            .flatten()
            .map(|&g| g as f64 * g as f64)
            .sum::<f64>()
            .sqrt();
        let max = self.adam.max_norm as f64;
        let clip = if max > 0.0 && norm > max {
            max / norm
        } else {
            1.0
        };
        self.adam.t += 1;
        let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        for (k, grad) in grads.iter().enumerate() {
            let (mut p, mut m, mut v) = (
                f64s(&self.params.values[k]),
                f64s(&self.m.values[k]),
                f64s(&self.v.values[k]),
            );
            let g = f64s(grad);
            optim_cpu::adam_step(&self.adam, self.adam.t, clip, &mut p, &g, &mut m, &mut v);
            for (dst, src) in [
                (&mut self.params.values[k], p),
                (&mut self.m.values[k], m),
                (&mut self.v.values[k], v),
            ] {
                dst.iter_mut().zip(src).for_each(|(d, s)| *d = s as f32);
            }
        }
        Ok(())
    }
}
