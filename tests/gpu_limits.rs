//! GPU limits and faults: chunked paths under a small binding cap give the same results as one
//! binding; an exhausted memory budget, an invalid request and a lost device are one error each
//! (never a panic or a hang), and the error sticks.

mod common;
use common::*;
use cssc::cloud::PointCloud;
use cssc::gpu::{Caps, GpuContext};
use cssc::render::backproject::{backproject, RgbdInput};
use cssc::render::splat::{splat, Footprint, GpuCloud};
use cssc::scene::analytic::demo_view;
use std::time::{Duration, Instant};

fn capped(memory: Option<u64>, binding: Option<u64>) -> GpuContext {
    GpuContext::with_caps(Caps { memory, binding }).unwrap()
}

#[test]
fn banded_backprojection_and_chunked_clouds_match_one_binding() {
    let small = capped(None, Some(1 << 20));
    assert_eq!(small.max_binding(), 1 << 20);
    let (cam, gt) = demo_view(10.0);
    let (depth, rgb, label) = (gt.depth_image(), gt.rgb_image(), gt.label_image());
    let mask: Vec<u8> = (0..cam.pixels()).map(|p| (p % 7 != 3) as u8).collect();
    let inp = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: Some(&label),
        mask: Some(&mask),
    };
    // 640x480 points need 4.7 MiB: five bands of one MiB
    assert!(cam.pixels() as u64 * 16 > 4 * small.max_binding());
    let banded = backproject(&small, &inp, &cam).unwrap();
    let whole = backproject(ctx(), &inp, &cam).unwrap();
    assert!(banded.len() > 200_000, "{}", banded.len());
    assert_eq!(banded.packed(), whole.packed());

    // A cloud grown by appends spreads over chunks of one binding and reads back in order.
    let packed = whole.packed();
    let cap = GpuCloud::chunk_capacity(&small);
    let mut grown = GpuCloud::upload_packed(&small, &packed[..1000], cap).unwrap();
    let mut at = 1000;
    for n in [cap - 10, 5, 3 * cap / 2, packed.len()] {
        let n = n.min(packed.len() - at);
        let buf = small.upload(&packed[at..at + n]);
        grown.append(&small, &buf, n).unwrap();
        at += n;
    }
    assert_eq!(at, packed.len());
    assert!(grown.num_chunks() >= 4, "{} chunks", grown.num_chunks());
    assert_eq!(grown.read(&small).unwrap(), packed);

    // Splatting the chunked cloud in bands gives the maps of one chunk and one band.
    let views = [cam, demo_view(40.0).0];
    let fp = Footprint::default();
    let a = splat(&small, &grown, &views, &fp).unwrap();
    let one = GpuCloud::upload(ctx(), &PointCloud::from_packed(&packed)).unwrap();
    assert_eq!(one.num_chunks(), 1);
    let b = splat(ctx(), &one, &views, &fp).unwrap();
    assert_eq!(
        a.hole_counts(&small).unwrap(),
        b.hole_counts(ctx()).unwrap()
    );
    let (ma, mb) = (a.read_maps(&small).unwrap(), b.read_maps(ctx()).unwrap());
    for (ma, mb) in ma.iter().zip(&mb) {
        assert_eq!(ma.depth, mb.depth);
        assert_eq!(ma.rgb, mb.rgb);
        assert_eq!(ma.label, mb.label);
    }
}

#[test]
fn memory_budget_is_an_out_of_memory_error_that_sticks() {
    let gpu = capped(Some(4 << 20), None);
    let a = gpu.upload(&vec![7u32; 1 << 18]); // 1 MiB
    assert_eq!(gpu.read::<u32>(&a, 4).unwrap(), vec![7; 4]);
    // Free buffers are dropped before a request is refused.
    drop(a);
    let b = gpu.scratch(3 << 20);
    gpu.check().unwrap();
    let c = gpu.scratch(2 << 20);
    let e = gpu.read::<u32>(&b, 1).unwrap_err().to_string();
    assert!(
        e.starts_with("GPU out of memory") && e.contains("CSSC_GPU_MEMORY=4 MiB"),
        "{e}"
    );
    assert!(!e.contains('\n'));
    drop((b, c));
    // Sticky: nothing computed after the fault reaches the host.
    let d = gpu.upload(&[1u32; 4]);
    assert_eq!(gpu.read::<u32>(&d, 4).unwrap_err().to_string(), e);
    assert_eq!(gpu.wait().unwrap_err().to_string(), e);
}

#[test]
fn an_invalid_request_is_an_error_not_a_panic() {
    let gpu = capped(None, None);
    let too_big = gpu.limits.max_buffer_size + 256;
    let b = gpu.scratch(too_big);
    let e = gpu.read::<u32>(&b, 1).unwrap_err().to_string();
    assert!(e.starts_with("GPU error on "), "{e}");
    assert!(!e.contains('\n'));
}

#[test]
fn a_lost_device_is_an_error_not_a_hang() {
    let gpu = capped(None, None);
    let a = gpu.upload(&[1u32, 2, 3, 4]);
    assert_eq!(gpu.read::<u32>(&a, 4).unwrap(), vec![1, 2, 3, 4]);
    gpu.device.destroy();
    let t = Instant::now();
    let b = gpu.upload(&[5u32; 64]);
    let e = gpu.read::<u32>(&b, 64).unwrap_err().to_string();
    assert!(e.contains("GPU device destroyed"), "{e}");
    assert!(gpu.wait().is_err());
    assert!(t.elapsed() < Duration::from_secs(30));
}
