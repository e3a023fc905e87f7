//! Scenes with known ground truth. [`analytic`]: rooms made of axis-aligned boxes with an exact
//! ray caster, the independent reference for renderers and the test data of the foundation.

pub mod analytic;
pub mod dataset;
pub mod lighting;
pub mod room;
pub mod sh3f;
