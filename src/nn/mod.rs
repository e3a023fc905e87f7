//! The neural-network engine the method's networks run and train on: GPU tensors, ops with
//! forward and backward passes as WGSL compute, each with a float64 CPU reference, a
//! define-by-run tape, modules, Adam/AdamW, and safetensors checkpoints.
//!
//! - [`tensor`]: f32 NCHW / NCDHW tensors in pooled storage buffers; [`param`]: trainable ones.
//! - [`tape`]: reverse-mode differentiation ([`tape::Var`], [`tape::Grads`]); [`ops`]: every
//!   op on the tape; [`module`]: the `Module` / `Forward` traits and the parameter builder.
//! - Kernel families: [`conv`] (register-blocked implicit GEMM), [`pconv`] (partial
//!   convolution), [`pool`] (max / average pooling, nearest up-sampling, view max-pooling),
//!   [`batchnorm`], [`linear`], [`elementwise`] (activations, masks), [`broadcast`] (add, sub,
//!   mul with broadcasting), [`softmax`], [`matmul`] (batched products), [`index`] (arg-max,
//!   gather), [`concat`], [`grid_sample`], [`loss`] (cross-entropy, L1 / MSE / smooth L1, total
//!   variation, entropy), [`reduce`] (sums), [`optim`] (Adam / AdamW with clipping).
//! - [`layers`]: layers as modules; [`unet`]: a small U-Net built from them;
//!   [`checkpoint`]: safetensors files of a module's parameters and buffers.
//!
//! CPU references (the whole crate's convention): the reference of kernel module `foo` is
//! `foo_cpu` beside it, with the GPU side's function names where there are functions
//! (`conv_cpu::forward` for `conv::forward`); here they are float64 loops written from the
//! definitions, which the tests compare the kernels with and check against finite differences.
//!
//! Every op records its work into the context's open command encoder and returns at once; the
//! queue runs it in order, so a chain of layers needs no waits until something is read back.

// Layer passes take their tensors one by one, like the kernels they launch.
#![allow(clippy::too_many_arguments)]

pub mod batchnorm;
pub mod batchnorm_cpu;
pub mod bench;
pub mod broadcast;
pub mod broadcast_cpu;
pub mod checkpoint;
pub mod concat;
pub mod conv;
pub mod conv_cpu;
pub mod elementwise;
pub mod elementwise_cpu;
pub mod grid_sample;
pub mod grid_sample_cpu;
pub mod index;
pub mod index_cpu;
pub mod init;
pub mod matmul;
pub mod matmul_cpu;
pub mod softmax;
pub mod softmax_cpu;

pub mod layers;
pub mod linear;
pub mod linear_cpu;
pub mod loss;
pub mod loss_cpu;
pub mod module;
pub mod ops;
pub mod optim;
pub mod optim_cpu;
pub mod param;
pub mod pconv;
pub mod pconv_cpu;
pub mod pool;
pub mod pool_cpu;
pub mod reduce;
pub mod stats;
pub mod tape;
pub mod tensor;
pub mod unet;

pub use param::Param;
pub use tensor::Tensor;
