//! Training sanity: a small U-Net overfits one batch with Adam (the loss falls by 10x), and a
//! checkpoint round-trip restores its outputs exactly.

use cssc::gpu::GpuContext;
use cssc::nn::loss::l1_masked;
use cssc::nn::optim::Adam;
use cssc::nn::unet::UNet;
use cssc::nn::{checkpoint, Tensor};
use cssc::rng::Rng;
use std::sync::Arc;

#[test]
fn unet_overfits_one_batch_and_checkpoints_round_trip() {
    let ctx = GpuContext::shared().unwrap();
    let (n, h, w) = (2, 16, 16);
    let mut rng = Rng::new(11);
    let xv = rng.fill(n * 3 * h * w, -1.0, 1.0);
    // a target the net must learn: a smooth function of the input, per pixel and neighbourhood
    let tv: Vec<f32> = (0..n * 2 * h * w)
        .map(|i| {
            let (b, c, q) = (i / (2 * h * w), (i / (h * w)) % 2, i % (h * w));
            let a = xv[(b * 3 + c) * h * w + q];
            let b2 = xv[(b * 3 + 2) * h * w + (q + 1) % (h * w)];
            0.5 * a - 0.3 * b2 + 0.2
        })
        .collect();
    let x = Arc::new(Tensor::from_slice(ctx, &[n, 3, h, w], &xv).unwrap());
    let t = Tensor::from_slice(ctx, &[n, 2, h, w], &tv).unwrap();
    let mask = Tensor::full(ctx, &[n, 1, h, w], 1.0).unwrap();
    let mut net = UNet::new(ctx, 3, 2, 8, 2, 1).unwrap();
    let mut adam = Adam {
        lr: 1e-2,
        max_norm: 10.0,
        ..Default::default()
    };
    let mut losses = Vec::new();
    for _ in 0..120 {
        for p in net.params() {
            p.zero_grad(ctx).unwrap();
        }
        let y = net.forward(ctx, x.clone()).unwrap();
        let loss = l1_masked(ctx, &y, &t, &mask).unwrap();
        losses.push(loss.value(ctx).unwrap());
        net.backward(ctx, &loss.grad).unwrap();
        adam.step(ctx, &mut net.params()).unwrap();
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    println!("loss {first} -> {last}");
    assert!(
        last * 10.0 < first,
        "loss fell only from {first} to {last}: {losses:?}"
    );

    // checkpoint round trip: same outputs after loading into a freshly initialised net
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unet.safetensors");
    let refs: Vec<&cssc::nn::Param> = net.params().into_iter().map(|p| &*p).collect();
    checkpoint::save(ctx, &path, &refs, Some(&adam)).unwrap();
    let mut other = UNet::new(ctx, 3, 2, 8, 2, 99).unwrap();
    let mut adam2 = Adam::default();
    checkpoint::load(ctx, &path, &mut other.params(), Some(&mut adam2)).unwrap();
    assert_eq!(adam2.t, adam.t);
    // batch statistics, not running ones, in training mode: outputs depend only on weights
    let a = net.forward(ctx, x.clone()).unwrap().read(ctx).unwrap();
    let b = other.forward(ctx, x.clone()).unwrap().read(ctx).unwrap();
    assert_eq!(a, b);

    // a model of another shape is refused with the mismatches listed
    let mut wide = UNet::new(ctx, 3, 2, 16, 2, 1).unwrap();
    let e = checkpoint::load(ctx, &path, &mut wide.params(), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("enc0.conv.weight: shape [8, 3, 3, 3] in the file, the model has [16, 3, 3, 3]"),
        "{e}"
    );
}

/// Same seed, same data: the same parameters after training, bit for bit (no layer of the
/// U-Net sums in an order that depends on scheduling).
#[test]
fn training_is_deterministic_for_a_seed() {
    let ctx = GpuContext::shared().unwrap();
    let mut rng = Rng::new(3);
    let xv = rng.fill(3 * 8 * 8, -1.0, 1.0);
    let tv = rng.fill(2 * 8 * 8, -1.0, 1.0);
    let run = || -> Vec<Vec<f32>> {
        let x = Arc::new(Tensor::from_slice(ctx, &[1, 3, 8, 8], &xv).unwrap());
        let t = Tensor::from_slice(ctx, &[1, 2, 8, 8], &tv).unwrap();
        let mask = Tensor::full(ctx, &[1, 1, 8, 8], 1.0).unwrap();
        let mut net = UNet::new(ctx, 3, 2, 4, 1, 5).unwrap();
        let mut adam = Adam::adamw(1e-2, 1e-2);
        for _ in 0..5 {
            for p in net.params() {
                p.zero_grad(ctx).unwrap();
            }
            let y = net.forward(ctx, x.clone()).unwrap();
            let loss = l1_masked(ctx, &y, &t, &mask).unwrap();
            net.backward(ctx, &loss.grad).unwrap();
            adam.step(ctx, &mut net.params()).unwrap();
        }
        net.params()
            .iter()
            .map(|p| p.value.read(ctx).unwrap())
            .collect()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
}

/// A failed save leaves the previous checkpoint whole; a damaged file is refused clearly.
#[test]
fn checkpoints_survive_failed_saves_and_refuse_damaged_files() {
    let ctx = GpuContext::shared().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.safetensors");
    let mut net = UNet::new(ctx, 3, 2, 4, 1, 8).unwrap();
    let refs: Vec<&cssc::nn::Param> = net.params().into_iter().map(|p| &*p).collect();
    checkpoint::save(ctx, &path, &refs, None).unwrap();
    let good = std::fs::read(&path).unwrap();
    // two parameters under one name: refused before anything is written
    let p = cssc::nn::Param::new(ctx, "enc0.conv.weight", &[1], &[0.0]).unwrap();
    let mut dup = refs.clone();
    dup.push(&p);
    assert!(checkpoint::save(ctx, &path, &dup, None).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), good);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        leftovers.len(),
        1,
        "temporary files left behind: {leftovers:?}"
    );
    // a truncated file (a crash of some other writer) is refused, not half-loaded
    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    let e = checkpoint::load(ctx, &path, &mut net.params(), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a safetensors file"), "{e}");
    // and a missing parameter is named
    std::fs::write(&path, &good).unwrap();
    let mut deeper = UNet::new(ctx, 3, 2, 4, 2, 8).unwrap();
    let e = checkpoint::load(ctx, &path, &mut deeper.params(), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("enc2.conv.weight: missing from the file"), "{e}");
}
