//! Every op on the tape, in one place for the networks: each lives beside its kernels (and its
//! float64 reference) in the module named after it.

pub use super::batchnorm::batch_norm;
pub use super::broadcast::{add, mul, sub};
pub use super::concat::{cat, reshape, split_channels};
pub use super::conv::conv;
pub use super::elementwise::{activation, masked, masked_fill, scaled};
pub use super::grid_sample::grid_sample;
pub use super::index::{argmax, gather};
pub use super::linear::linear;
pub use super::loss::{cross_entropy, entropy, pointwise, tv, Pointwise};
pub use super::matmul::{matmul, transpose};
pub use super::pconv::pconv;
pub use super::pool::{avg_pool, max_pool, upsample, view_max, Window};
pub use super::reduce::{mean, sum_scaled};
pub use super::softmax::{log_softmax, softmax};
