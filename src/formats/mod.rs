//! File formats of SPEC.md. Readers validate and name the file in every error; writers go through
//! [`crate::atomic`] so a failed run never leaves a partial file where a good one was expected.

pub mod npy;
pub mod ply;
pub mod png;
pub mod tensors;
