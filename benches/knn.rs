//! Nearest-neighbour benchmark at the seed's size: 800k queries against 800k targets (surface
//! samples of the analytic room, the second set jittered), GPU grid against the CPU kd-tree
//! (kiddo, build + queries, all cores) in the same run.

use criterion::{criterion_group, Criterion, Throughput};
use cssc::eval::knn::nearest_gpu;
use cssc::eval::knn_cpu;
use cssc::gpu::GpuContext;
use cssc::scene::analytic::BoxScene;

fn clouds(n: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let room = BoxScene::demo_room();
    let gt = room.sample_surface(n, 1).positions;
    let mut pred = room.sample_surface(n, 2).positions;
    for (i, p) in pred.iter_mut().enumerate() {
        p[1] += ((i % 13) as f32 - 6.0) * 0.002;
    }
    (gt, pred)
}

fn bench(c: &mut Criterion) {
    let ctx = GpuContext::shared().expect("Vulkan adapter");
    let n = 800_000;
    let (gt, pred) = clouds(n);
    eprintln!("adapter: {} | {n} x {n}", ctx.info.name);
    let mut g = c.benchmark_group("knn_800k_x_800k");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("gpu_grid", |b| {
        b.iter(|| nearest_gpu(ctx, &gt, &pred).unwrap())
    });
    g.bench_function("cpu_kdtree", |b| {
        b.iter(|| knn_cpu::nearest(&gt, &pred).unwrap())
    });
    g.finish();
    let time = |f: &dyn Fn()| {
        cssc::gpu::bench::median_ms(3, || {
            f();
            Ok(())
        })
        .expect("timing")
            / 1e3
    };
    let gpu = time(&|| drop(nearest_gpu(ctx, &gt, &pred).unwrap()));
    let cpu = time(&|| drop(knn_cpu::nearest(&gt, &pred).unwrap()));
    println!(
        "knn 800k x 800k: GPU grid {:.0} ms, CPU kd-tree {:.0} ms; GPU/CPU speed ratio {:.2}x",
        gpu * 1e3,
        cpu * 1e3,
        cpu / gpu
    );
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
