//! `cssc bench`: shader-level microbenchmarks. Every row times one kernel pass on the GPU
//! (median of several runs, after a warm-up that also compiles the pipeline) and gives the
//! relative L2 error of its output against the CPU reference on the same inputs. Kernel rows
//! also give the device time of one more run (timestamp queries around each dispatch).
//!
//! Each kernel family's module builds its rows with [`crate::gpu::bench`] as a
//! [`Suite`](crate::gpu::bench::Suite) (a function giving rows to a callback); the list of
//! suites is registered here, at the top, so that no kernel family imports this module:
//! [`pipeline`] (splat, back-projection, nearest neighbours, voxelization, projection), the
//! NN engine's kernels, and the networks.

pub mod pipeline;

use crate::gpu::bench::Suite;

/// Every suite, in the order `cssc bench` prints its rows.
pub const SUITES: &[Suite] = &[
    pipeline::rows,
    crate::nn::bench::conv_rows,
    crate::nn::bench::other_rows,
    crate::nets::bench::rows,
];
