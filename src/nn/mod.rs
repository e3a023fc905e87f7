//! The neural-network engine the method's networks run and train on: GPU tensors, layers with
//! explicit forward and backward passes as WGSL compute, each with a float64 CPU reference,
//! Adam/AdamW, and safetensors checkpoints.
//!
//! - [`tensor`]: f32 NCHW / NCDHW tensors in pooled storage buffers; [`param`]: trainable ones.
//! - [`conv`]: convolution 2-D / 3-D (register-blocked implicit GEMM), [`conv_cpu`] its reference;
//!   [`pconv`]: partial convolution.
//! - [`pool`]: max / average pooling, nearest up-sampling, view max-pooling.
//! - [`batchnorm`], [`linear`], [`elementwise`] (activations), [`concat`], [`grid_sample`].
//! - [`loss`]: weighted cross-entropy with an ignore label, masked L1; [`reduce`]: sums.
//! - [`optim`]: Adam / AdamW with gradient clipping; [`checkpoint`]: safetensors files.
//! - [`layers`]: the layers as objects that keep what their backward pass needs;
//!   [`unet`]: a small U-Net built from them.
//!
//! CPU references (the whole crate's convention): the reference of kernel module `foo` is
//! `foo_cpu` beside it, with the GPU side's function names where there are functions
//! (`conv_cpu::forward` for `conv::forward`); here they are float64 loops written from the
//! definitions, which the tests compare the kernels with and check against finite differences.
//!
//! Every op submits its own work to the queue and returns at once; the queue runs it in
//! order, so a chain of layers needs no waits until something is read back.

// Layer passes take their tensors one by one, like the kernels they launch.
#![allow(clippy::too_many_arguments)]

pub mod batchnorm;
pub mod batchnorm_cpu;
pub mod bench;
pub mod checkpoint;
pub mod concat;
pub mod conv;
pub mod conv_cpu;
pub mod elementwise;
pub mod elementwise_cpu;
pub mod grid_sample;
pub mod grid_sample_cpu;
pub mod init;

pub mod layers;
pub mod linear;
pub mod linear_cpu;
pub mod loss;
pub mod loss_cpu;
pub mod optim;
pub mod optim_cpu;
pub mod param;
pub mod pconv;
pub mod pconv_cpu;
pub mod pool;
pub mod pool_cpu;
pub mod reduce;
pub mod tensor;
pub mod unet;

pub use param::Param;
pub use tensor::Tensor;
