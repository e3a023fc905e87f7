//! The neural-network engine the method's networks run and train on: GPU tensors, layers with
//! explicit forward and backward passes as WGSL compute, each with a float64 CPU reference.
//!
//! - [`tensor`]: f32 NCHW / NCDHW tensors in pooled storage buffers.
//! - [`conv`]: convolution 2-D / 3-D (implicit GEMM), [`conv_cpu`] its reference.

pub mod conv;
pub mod bench;
pub mod conv_cpu;
pub mod elementwise;
pub mod init;
pub mod launch;
pub mod reduce;
pub mod tensor;

pub use tensor::Tensor;
