//! Networks as modules: a [`Module`] lists its parameters and buffers (batch-norm running
//! statistics) under dotted names (`enc.0.conv.weight`, the checkpoint names) and its
//! train / eval switches; single-input layers also implement [`Forward`], which runs on
//! `&self` with a [`Tape`]. [`Init`] builds parameters: it carries the name prefix and the
//! seeded generator of a network's initialisation.

use super::param::Param;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use crate::rng::Rng;
use anyhow::Result;
use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};

/// State that is saved but not trained (batch-norm running statistics).
pub struct Buffer {
    pub name: String,
    pub value: Tensor,
}

/// One thing a module holds.
pub enum Item<'a> {
    Param(&'a Param),
    Buffer(&'a Buffer),
    /// A train / eval switch (true = training).
    Mode(&'a AtomicBool),
}

pub trait Module: Send + Sync {
    /// Every parameter, buffer and mode switch, children first in definition order.
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>));

    fn params(&self) -> Vec<&Param> {
        let mut v = Vec::new();
        self.visit(&mut |i| {
            if let Item::Param(p) = i {
                v.push(p)
            }
        });
        v
    }

    fn buffers(&self) -> Vec<&Buffer> {
        let mut v = Vec::new();
        self.visit(&mut |i| {
            if let Item::Buffer(b) = i {
                v.push(b)
            }
        });
        v
    }

    /// Training (batch statistics, running statistics updated) or evaluation mode.
    fn set_training(&self, on: bool) {
        self.visit(&mut |i| {
            if let Item::Mode(m) = i {
                m.store(on, Ordering::Relaxed)
            }
        });
    }

    /// Number of trainable values.
    fn param_count(&self) -> usize {
        self.params().iter().map(|p| p.numel()).sum()
    }
}

/// A layer with one input and one output.
pub trait Forward: Module {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var>;
}

/// Modules one after the other.
pub struct Sequential(pub Vec<Box<dyn Forward>>);

impl Module for Sequential {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for m in &self.0 {
            m.visit(f);
        }
    }
}

impl Forward for Sequential {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let mut h = x.clone();
        for m in &self.0 {
            h = m.forward(t, &h)?;
        }
        Ok(h)
    }
}

/// Builds parameters under a name prefix from one seeded generator (PyTorch's default
/// initialisation schemes live in [`init`](super::init)).
#[derive(Clone)]
pub struct Init<'c> {
    pub ctx: &'c GpuContext,
    rng: Rc<RefCell<Rng>>,
    prefix: String,
}

impl<'c> Init<'c> {
    pub fn new(ctx: &'c GpuContext, seed: u64) -> Self {
        Init {
            ctx,
            rng: Rc::new(RefCell::new(Rng::new(seed))),
            prefix: String::new(),
        }
    }

    /// The builder of a child named `name` (`prefix.name`).
    pub fn sub(&self, name: impl std::fmt::Display) -> Self {
        Init {
            ctx: self.ctx,
            rng: self.rng.clone(),
            prefix: self.name(&name.to_string()),
        }
    }

    /// The full name of `leaf` under this prefix.
    pub fn name(&self, leaf: &str) -> String {
        if self.prefix.is_empty() {
            leaf.to_string()
        } else {
            format!("{}.{leaf}", self.prefix)
        }
    }

    /// A parameter `leaf` of `shape` filled by `fill` from the generator.
    pub fn param(
        &self,
        leaf: &str,
        shape: &[usize],
        fill: impl FnOnce(&mut Rng, usize) -> Vec<f32>,
    ) -> Result<Param> {
        let n = shape.iter().product();
        let data = fill(&mut self.rng.borrow_mut(), n);
        Param::new(self.ctx, self.name(leaf), shape, &data)
    }

    /// A parameter `leaf` of `shape` holding `value` everywhere.
    pub fn constant(&self, leaf: &str, shape: &[usize], value: f32) -> Result<Param> {
        self.param(leaf, shape, |_, n| vec![value; n])
    }

    /// A buffer `leaf` holding `data`.
    pub fn buffer(&self, leaf: &str, shape: &[usize], data: &[f32]) -> Result<Buffer> {
        Ok(Buffer {
            name: self.name(leaf),
            value: Tensor::from_slice(self.ctx, shape, data)?,
        })
    }
}
