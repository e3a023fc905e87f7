//! Splatting benchmark: ~300k back-projected points of the analytic room into the 20 action views
//! at 224x224 plus one 640x480 view, GPU and CPU reference in the same run. Criterion reports
//! points per second; a closing line gives the GPU/CPU ratio from medians of the same run (the
//! z-buffered splat with its hole area, with its maps read back, and the hole counts alone).

use criterion::{criterion_group, Criterion, Throughput};
use cssc::camera::{action_intrinsics, Intrinsics, SceneFrame};
use cssc::gpu::GpuContext;
use cssc::render::backproject::RgbdInput;
use cssc::render::backproject_cpu;
use cssc::render::splat::{self, Footprint, GpuCloud};
use cssc::render::{coverage, splat_cpu};
use cssc::scene::analytic::{demo_input_camera, BoxScene};
use std::time::Instant;

fn setup() -> (cssc::cloud::PointCloud, Vec<cssc::camera::Camera>) {
    let v0 = demo_input_camera();
    let m = BoxScene::demo_room().render(&v0, 10.0);
    let (d, c, l) = (m.depth_image(), m.rgb_image(), m.label_image());
    let inp = RgbdInput {
        depth: &d,
        rgb: Some(&c),
        label: Some(&l),
        mask: None,
    };
    let mut cloud = backproject_cpu::backproject(&inp, &v0).unwrap();
    cloud.positions.truncate(300_000);
    cloud.colors.truncate(300_000);
    cloud.labels.truncate(300_000);
    let (centre, _) = cloud.bounding_sphere().unwrap();
    let frame = SceneFrame::new(centre, v0.position());
    let mut cams = frame.action_cameras(action_intrinsics(224));
    cams.push(Intrinsics::default_input().with_pose(cams[4].world_from_camera));
    (cloud, cams)
}

fn median<T>(mut f: impl FnMut() -> T, n: usize) -> f64 {
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let s = Instant::now();
            std::hint::black_box(f());
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[n / 2]
}

fn bench(c: &mut Criterion) {
    let ctx = GpuContext::shared().expect("Vulkan adapter");
    let (cloud, cams) = setup();
    let gcloud = GpuCloud::upload(ctx, &cloud).unwrap();
    eprintln!(
        "adapter: {} | {} points, {} views",
        ctx.info.name,
        cloud.len(),
        cams.len()
    );
    let mut g = c.benchmark_group("splat_300k_20x224_plus_640x480");
    g.sample_size(10);
    g.throughput(Throughput::Elements(cloud.len() as u64));
    for (name, fp) in [
        ("adaptive", Footprint::default()),
        ("point1", Footprint::Square(1)),
    ] {
        g.bench_function(format!("gpu_{name}_hole_area"), |b| {
            b.iter(|| {
                splat::splat(ctx, &gcloud, &cams, &fp)
                    .unwrap()
                    .hole_area(ctx)
                    .unwrap()
            })
        });
        g.bench_function(format!("gpu_{name}_hole_counts"), |b| {
            b.iter(|| coverage::hole_counts(ctx, &gcloud, &cams, &fp).unwrap())
        });
        g.bench_function(format!("gpu_{name}_maps"), |b| {
            b.iter(|| {
                splat::splat(ctx, &gcloud, &cams, &fp)
                    .unwrap()
                    .read_maps(ctx)
                    .unwrap()
            })
        });
        g.bench_function(format!("cpu_{name}"), |b| {
            b.iter(|| splat_cpu::splat(&cloud, &cams, &fp))
        });
    }
    g.finish();
    for (name, fp) in [
        ("adaptive", Footprint::default()),
        ("point1", Footprint::Square(1)),
    ] {
        let gpu = median(
            || {
                (splat::splat(ctx, &gcloud, &cams, &fp)
                    .unwrap()
                    .hole_area(ctx)
                    .unwrap(),)
            },
            9,
        );
        let gpu_maps = median(
            || {
                (splat::splat(ctx, &gcloud, &cams, &fp)
                    .unwrap()
                    .read_maps(ctx)
                    .unwrap(),)
            },
            9,
        );
        let counts = median(
            || coverage::hole_counts(ctx, &gcloud, &cams, &fp).unwrap(),
            9,
        );
        let cpu = median(|| splat_cpu::splat(&cloud, &cams, &fp), 5);
        let mpts = |t: f64| cloud.len() as f64 / t / 1e6;
        println!(
            "splat {name}: GPU {:.2} ms ({:.1} Mpts/s), GPU+maps {:.2} ms, GPU hole counts only {:.2} ms, CPU reference {:.2} ms ({:.1} Mpts/s); GPU/CPU speed ratio {:.2}x (with maps {:.2}x, counts only {:.2}x)",
            gpu * 1e3, mpts(gpu), gpu_maps * 1e3, counts * 1e3, cpu * 1e3, mpts(cpu), cpu / gpu, cpu / gpu_maps, cpu / counts
        );
    }
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
