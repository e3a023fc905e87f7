//! cssc: point cloud scene completion with joint color and semantic estimation from a single
//! RGB-D image, by progressive view inpainting (Zhang, Han et al.), as WGSL compute on wgpu.
//!
//! Module map (follows the method's pipeline):
//! - [`gpu`]: headless device, embedded WGSL kernels, buffer helpers.
//! - [`atomic`]: atomic file writes (below everything that writes files).
//! - [`formats`]: PNG images, PLY clouds, `.npy` arrays.
//! - [`frame`]: an RGB-D frame as sensors and datasets give it (camera formats, no pose, depth scales).
//! - [`mesh`]: triangle meshes and their loaders (OBJ, glTF), below the rasteriser and scenes.
//! - [`cloud`]: the colored, labeled point cloud every stage exchanges.
//! - [`camera`]: pinhole cameras (OpenCV axes) and the 20-view action space.
//! - [`agent`]: the view-planning agent (A3C actor-critic, DQN baseline) and its MDP over [`complete`].
//! - [`method`]: the method as users run it (the options of `cssc complete`, planners built by kind).
//! - [`complete`]: the method's scheduler (plan, splat, project, inpaint, back-project, merge), stages, planners, rewards.
//! - [`batch`]: `cssc batch` manifests, shards and per-scene result folders.
//! - [`eval`]: the seed's metrics (chamfer, completeness/accuracy, voxel IoU) and nearest neighbours.
//! - [`html`]: self-contained HTML pages (the point-cloud viewer of the reports, the benchmark index).
//! - [`plot`]: a raster canvas with a pixel font for the pictures (curves, benchmark plots).
//! - [`rng`]: the seeded random generator every module draws from.
//! - [`runloop`]: the loop every training run shares (progress, interrupt, checkpoint cadence).
//! - [`render`]: back-projection (image -> points) and z-buffered point splatting (points -> images).
//! - [`benchmark`]: `cssc benchmark`, the seed's tables on a dataset split, with pictures.
//! - [`bench`]: `cssc bench`, shader-level microbenchmarks against the CPU references.
//! - [`labels`]: the 11 semantic classes of SPEC.md.
//! - [`nn`]: the neural-network engine (tensors, layers forward/backward in WGSL, Adam, checkpoints).
//! - [`volume`]: voxel grids, voxelization, SSCNet's TSDF encoding, the differentiable projection layer.
//! - [`scene`]: scenes with known ground truth (analytic box rooms and their ray caster).
//! - [`nets`]: the six networks of the method on the engine.
//!
//! CPU references: the reference of every kernel module `foo` is `foo_cpu` beside it (rayon or
//! plain loops, float64 where a kernel is arithmetic), with the GPU side's function names
//! (`splat_cpu::splat`, `conv_cpu::forward`); the tests compare each kernel with it.

// `!(a > b)` is used on purpose: it is true for NaN, which must be refused.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// Warnings that let a command go on (a missing texture, an unmapped GPU list) go to stderr as
/// one `warning: ...` line each, unless [`set_quiet`] silenced them (the fuzz harness).
pub fn warn(msg: &str) {
    if !QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        eprintln!("warning: {msg}");
    }
}

static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Silence (or restore) [`warn`].
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, std::sync::atomic::Ordering::Relaxed);
}

/// A `--flag` choice by its name, as clap parses it, for the edges that are not clap (the
/// Python binding): the same names, and the same list of them in the error.
pub fn parse_choice<T: clap::ValueEnum>(what: &str, name: &str) -> anyhow::Result<T> {
    T::from_str(name, false).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(T::to_possible_value)
            .filter(|p| !p.is_hide_set())
            .map(|p| p.get_name().to_string())
            .collect();
        anyhow::anyhow!("unknown {what} {name:?}: use {}", names.join(", "))
    })
}

pub mod agent;
pub mod atomic;
pub mod batch;
pub mod bench;
pub mod benchmark;
pub mod camera;
pub mod cloud;
pub mod complete;
pub mod eval;
pub mod formats;
pub mod frame;
pub mod gpu;
pub mod html;
pub mod labels;
pub mod mesh;
pub mod method;
pub mod nets;
pub mod nn;
pub mod plot;
pub mod render;
pub mod rng;
pub mod runloop;
pub mod scene;
pub mod train;
pub mod volume;
