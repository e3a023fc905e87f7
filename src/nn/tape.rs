//! The define-by-run tape: reverse-mode differentiation of the networks.
//!
//! How it works: every op takes its inputs as [`Var`]s (a tensor and, when it is tracked, its
//! index on the tape), computes its output on the GPU and, when the tape records and some input
//! is tracked, appends a node holding the input indices and a backward closure that keeps what
//! the op's backward pass needs (input tensors shared by `Arc`, cached indices, ...).
//! [`Tape::backward`] walks the nodes in reverse from the loss: each node's closure maps the
//! gradient of its output to gradients of its inputs, which add up where a tensor was used more
//! than once (skips, residuals, a trunk shared by several heads). Parameters enter the tape as
//! leaves ([`Tape::param`]); their gradients land in [`Grads`], keyed by parameter, for the
//! optimiser. An inference tape ([`Tape::inference`]) records nothing, so activations are
//! dropped as soon as the forward pass stops using them.

use super::elementwise::axpy;
use super::param::Param;
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};
use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::Arc;

/// A tensor as an op sees it: its value and, when it is tracked, its node on the tape.
#[derive(Clone)]
pub struct Var {
    id: Option<usize>,
    value: Arc<Tensor>,
}

impl std::fmt::Debug for Var {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Var({:?}, {:?})", self.id, self.value.shape)
    }
}

impl crate::gpu::Buffered for Var {
    fn gpu_buffer(&self) -> &wgpu::Buffer {
        self.value.buffer()
    }
}

impl std::ops::Deref for Var {
    type Target = Tensor;
    fn deref(&self) -> &Tensor {
        &self.value
    }
}

impl Var {
    /// A value no gradient flows into (inputs, targets, masks).
    pub fn constant(t: Tensor) -> Var {
        Var {
            id: None,
            value: Arc::new(t),
        }
    }

    /// A shared value no gradient flows into.
    pub fn shared(t: Arc<Tensor>) -> Var {
        Var { id: None, value: t }
    }

    pub fn is_tracked(&self) -> bool {
        self.id.is_some()
    }

    /// The value, shared (for a backward closure to keep).
    pub fn arc(&self) -> Arc<Tensor> {
        self.value.clone()
    }

    /// The same value, untracked: no gradient flows back through the result.
    pub fn detach(&self) -> Var {
        Var::shared(self.value.clone())
    }
}

/// A node's backward pass: the gradient of its output to those of its inputs (in order;
/// `None` where an input gets none).
pub type Backward = Box<dyn FnOnce(&GpuContext, &Tensor) -> Result<Vec<Option<Tensor>>>>;

enum Node {
    /// A tracked input: its gradient is kept for [`Grads::of`].
    Leaf,
    /// A parameter: its gradient goes to [`Grads::param`].
    Param(u64),
    Op {
        inputs: Vec<Option<usize>>,
        backward: Backward,
    },
}

/// The record of one forward pass on one device (see the module docs).
pub struct Tape<'c> {
    ctx: &'c GpuContext,
    recording: bool,
    nodes: RefCell<Vec<Node>>,
}

impl<'c> Tape<'c> {
    /// A tape that records, for training and gradient checks.
    pub fn new(ctx: &'c GpuContext) -> Self {
        Tape {
            ctx,
            recording: true,
            nodes: RefCell::new(Vec::new()),
        }
    }

    /// A tape that records nothing: inference keeps no activations.
    pub fn inference(ctx: &'c GpuContext) -> Self {
        Tape {
            ctx,
            recording: false,
            nodes: RefCell::new(Vec::new()),
        }
    }

    /// The device the ops run on.
    pub fn ctx(&self) -> &'c GpuContext {
        self.ctx
    }

    pub fn is_recording(&self) -> bool {
        self.recording
    }

    /// Nodes recorded so far.
    pub fn len(&self) -> usize {
        self.nodes.borrow().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn push(&self, node: Node) -> usize {
        let mut n = self.nodes.borrow_mut();
        n.push(node);
        n.len() - 1
    }

    /// A parameter as a leaf of this tape (its value is shared, not copied).
    pub fn param(&self, p: &Param) -> Var {
        Var {
            id: self.recording.then(|| self.push(Node::Param(p.uid))),
            value: p.value.clone(),
        }
    }

    /// An input whose gradient is wanted (gradient checks, the projection layer's volume).
    pub fn leaf(&self, t: Arc<Tensor>) -> Var {
        Var {
            id: self.recording.then(|| self.push(Node::Leaf)),
            value: t,
        }
    }

    /// The output `out` of an op on `inputs`, with its backward pass. Nothing is recorded
    /// (and `backward` is dropped) when the tape does not record or no input is tracked.
    pub fn record(
        &self,
        inputs: &[&Var],
        out: Tensor,
        backward: impl FnOnce(&GpuContext, &Tensor) -> Result<Vec<Option<Tensor>>> + 'static,
    ) -> Var {
        let id = (self.recording && inputs.iter().any(|v| v.id.is_some())).then(|| {
            self.push(Node::Op {
                inputs: inputs.iter().map(|v| v.id).collect(),
                backward: Box::new(backward),
            })
        });
        Var {
            id,
            value: Arc::new(out),
        }
    }

    /// Gradients of the scalar `loss` (a one-element tensor) with respect to every parameter
    /// and tracked input that it depends on. Consumes the tape (and frees its activations).
    pub fn backward(self, loss: &Var) -> Result<Grads> {
        let ctx = self.ctx;
        if loss.numel() != 1 {
            bail!("backward needs a scalar loss, got shape {:?}", loss.shape);
        }
        let Some(root) = loss.id else {
            bail!("the loss does not depend on anything tracked on this tape");
        };
        let nodes = self.nodes.into_inner();
        let mut grads: Vec<Option<Tensor>> = (0..nodes.len()).map(|_| None).collect();
        grads[root] = Some(Tensor::full(ctx, &loss.shape, 1.0)?);
        let mut out = Grads::default();
        for (i, node) in nodes.into_iter().enumerate().rev() {
            let Some(g) = grads[i].take() else {
                continue;
            };
            match node {
                Node::Leaf => {
                    out.vars.insert(i, g);
                }
                Node::Param(uid) => accumulate(ctx, out.params.entry(uid).or_default(), g)?,
                Node::Op { inputs, backward } => {
                    let gin = backward(ctx, &g)?;
                    if gin.len() != inputs.len() {
                        bail!(
                            "an op's backward gave {} gradients for {} inputs",
                            gin.len(),
                            inputs.len()
                        );
                    }
                    for (j, gi) in inputs.into_iter().zip(gin) {
                        if let (Some(j), Some(gi)) = (j, gi) {
                            accumulate(ctx, &mut grads[j], gi)?;
                        }
                    }
                }
            }
        }
        Ok(out)
    }
}

/// `slot += g` (or `slot = g` when empty).
fn accumulate(ctx: &GpuContext, slot: &mut Option<Tensor>, g: Tensor) -> Result<()> {
    match slot {
        None => *slot = Some(g),
        Some(s) => {
            if s.shape != g.shape {
                bail!(
                    "gradients of shapes {:?} and {:?} for one tensor",
                    s.shape,
                    g.shape
                );
            }
            axpy(ctx, 1.0, &g, s)?;
        }
    }
    Ok(())
}

/// The gradients one backward pass produced.
#[derive(Default)]
pub struct Grads {
    params: HashMap<u64, Option<Tensor>>,
    vars: HashMap<usize, Tensor>,
}

impl Grads {
    /// dL/dp, if the loss depends on `p`.
    pub fn param(&self, p: &Param) -> Option<&Tensor> {
        self.params.get(&p.uid).and_then(|g| g.as_ref())
    }

    /// dL/dv for a leaf made by [`Tape::leaf`].
    pub fn of(&self, v: &Var) -> Option<&Tensor> {
        v.id.and_then(|i| self.vars.get(&i))
    }

    /// Add `other`'s parameter gradients into these (several backward passes, one step).
    pub fn add(&mut self, ctx: &GpuContext, other: Grads) -> Result<()> {
        for (uid, g) in other.params {
            if let Some(g) = g {
                accumulate(ctx, self.params.entry(uid).or_default(), g)?;
            }
        }
        Ok(())
    }
}
