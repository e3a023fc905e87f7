//! Command definitions (clap) and dispatch; one module per command family.

mod agent;
mod batch;
mod bench;
mod benchmark;
mod complete;
mod dataset;
mod eval;
mod images;
mod info;
mod render;
mod rgbd;
mod train;
mod volume;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cssc",
    version,
    about = "Point cloud scene completion with joint color and semantic estimation from a single RGB-D image"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The adapter in use (name, driver, backend), its features and limits.
    Info(info::InfoArgs),
    /// Ground-truth rgb.png depth.png label.png of a scene file or one mesh (+ points.ply).
    Render(render::RenderArgs),
    /// Splat a point cloud into a camera: rgb.png depth.png label.png hole.png.
    Splat(images::SplatArgs),
    /// Back-project an RGB-D (+ label) image into a colored, labeled point cloud.
    Backproject(images::BackprojectArgs),
    /// The embedded default scene end to end: render input, complete, evaluate, write results.
    Demo(complete::DemoArgs),
    /// Complete a scene from one RGB-D image (+ labels): completed.ply, report.json, images.
    Complete(complete::CompleteArgs),
    /// Many scenes from a JSON-lines manifest: one shard of them, resumable, per-scene results.
    Batch(batch::BatchArgs),
    /// Generated rooms: input views, ground-truth clouds and view maps (deterministic, resumable).
    Dataset(dataset::DatasetArgs),
    /// The seed's Tables 1 and 2 on a dataset split (every method row), with plots and strips.
    Benchmark(benchmark::BenchmarkArgs),
    /// A turntable strip of a point cloud: 8 azimuths side by side in one PNG.
    View(benchmark::ViewArgs),
    /// Shader-level microbenchmarks against the CPU references.
    Bench(bench::BenchArgs),
    /// Voxelize a labeled cloud into a grid, or encode a depth image as SSCNet's flipped TSDF.
    Voxelize(volume::VoxelizeArgs),
    /// The projection layer: depth and class maps of a volume at a camera (and its gradients).
    Project(volume::ProjectArgs),
    /// Chamfer distance, completeness/accuracy and voxel IoU of a prediction against ground truth.
    Eval(eval::EvalArgs),
    /// Train a stage's nets on a `cssc dataset` folder (or `eval`: the per-stage table).
    Train(train::TrainArgs),
}

pub fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Info(a) => info::run(a),
        Command::Splat(a) => images::splat(a),
        Command::Render(a) => render::run(a),
        Command::Backproject(a) => images::backproject(a),
        Command::Eval(a) => eval::run(a),
        Command::Voxelize(a) => volume::voxelize(a),
        Command::Bench(a) => bench::run(a),
        Command::Demo(a) => complete::demo(a),
        Command::Dataset(a) => dataset::run(a),
        Command::Complete(a) => complete::run(a),
        Command::Batch(a) => batch::run(a),
        Command::Benchmark(a) => benchmark::run(a),
        Command::View(a) => benchmark::view(a),
        Command::Project(a) => volume::project(a),
        Command::Train(a) => train::run(a),
    }
}
