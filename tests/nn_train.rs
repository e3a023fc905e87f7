//! Training sanity on the tape: a small U-Net overfits one batch with Adam (the loss falls by
//! 10x), training is bit-for-bit repeatable, and checkpoints round-trip parameters, batch-norm
//! statistics and optimiser state, refusing files of another net or shape.

use cssc::gpu::GpuContext;
use cssc::nn::module::{Forward, Module};
use cssc::nn::ops::{self, Pointwise};
use cssc::nn::optim::Adam;
use cssc::nn::tape::{Tape, Var};
use cssc::nn::unet::UNet;
use cssc::nn::{checkpoint, Tensor};
use cssc::rng::Rng;

/// One Adam step of `net` on masked L1 towards `target`; returns the loss before the step.
fn step(ctx: &GpuContext, net: &UNet, adam: &mut Adam, x: &Var, target: &Tensor) -> f32 {
    let (n, h, w) = (x.shape[0], x.shape[2], x.shape[3]);
    let mask = Tensor::full(ctx, &[n, 1, h, w], 1.0).unwrap();
    let t = Tape::new(ctx);
    let y = net.forward(&t, x).unwrap();
    let loss = ops::pointwise(&t, Pointwise::L1, &y, target, &mask).unwrap();
    let value = loss.read(ctx).unwrap()[0];
    let grads = t.backward(&loss).unwrap();
    adam.step(ctx, &net.params(), &grads).unwrap();
    value
}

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
    let x = Var::constant(Tensor::from_slice(ctx, &[n, 3, h, w], &xv).unwrap());
    let t = Tensor::from_slice(ctx, &[n, 2, h, w], &tv).unwrap();
    let net = UNet::new(ctx, 3, 2, 8, 2, 1).unwrap();
    let mut adam = Adam {
        lr: 1e-2,
        max_norm: 10.0,
        ..Default::default()
    };
    let losses: Vec<f32> = (0..120)
        .map(|_| step(ctx, &net, &mut adam, &x, &t))
        .collect();
    let (first, last) = (losses[0], *losses.last().unwrap());
    println!("loss {first} -> {last}");
    assert!(
        last * 10.0 < first,
        "loss fell only from {first} to {last}: {losses:?}"
    );

    // checkpoint round trip: the same eval-mode outputs (running statistics included) after
    // loading into a freshly initialised net
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unet.safetensors");
    let meta = [("net", "unet"), ("size", "test")];
    checkpoint::save(ctx, &path, &net, &meta, Some(&adam)).unwrap();
    let other = UNet::new(ctx, 3, 2, 8, 2, 99).unwrap();
    let mut adam2 = Adam::default();
    checkpoint::load(ctx, &path, &other, &meta, Some(&mut adam2)).unwrap();
    assert_eq!(adam2.t, adam.t);
    assert_eq!(adam2.state.len(), net.params().len());
    net.set_training(false);
    other.set_training(false);
    let eval = |m: &UNet| {
        m.forward(&Tape::inference(ctx), &x)
            .unwrap()
            .read(ctx)
            .unwrap()
    };
    let (a, b) = (eval(&net), eval(&other));
    assert_eq!(a, b);
    // the running statistics are what eval mode uses: a fresh net's differ
    let fresh = UNet::new(ctx, 3, 2, 8, 2, 1).unwrap();
    fresh.set_training(false);
    assert_ne!(eval(&fresh), a);

    // a model of another shape, or a checkpoint of another net, is refused naming what differs
    let wide = UNet::new(ctx, 3, 2, 16, 2, 1).unwrap();
    let e = checkpoint::load(ctx, &path, &wide, &meta, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("enc0.conv.weight: shape [8, 3, 3, 3] in the file, the model has [16, 3, 3, 3]"),
        "{e}"
    );
    let e = checkpoint::load(ctx, &path, &other, &[("net", "seg")], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("net \"unet\", expected net seg"), "{e}");
}

/// Same seed, same data: the same parameters after training, bit for bit (no op of the U-Net
/// sums in an order that depends on scheduling).
#[test]
fn training_is_deterministic_for_a_seed() {
    let ctx = GpuContext::shared().unwrap();
    let mut rng = Rng::new(3);
    let xv = rng.fill(3 * 8 * 8, -1.0, 1.0);
    let tv = rng.fill(2 * 8 * 8, -1.0, 1.0);
    let run = || -> Vec<Vec<f32>> {
        let x = Var::constant(Tensor::from_slice(ctx, &[1, 3, 8, 8], &xv).unwrap());
        let t = Tensor::from_slice(ctx, &[1, 2, 8, 8], &tv).unwrap();
        let net = UNet::new(ctx, 3, 2, 4, 1, 5).unwrap();
        let mut adam = Adam::adamw(1e-2, 1e-2);
        for _ in 0..5 {
            step(ctx, &net, &mut adam, &x, &t);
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
    let net = UNet::new(ctx, 3, 2, 4, 1, 8).unwrap();
    checkpoint::save(ctx, &path, &net, &[], None).unwrap();
    let good = std::fs::read(&path).unwrap();
    // two tensors under one name: refused before anything is written
    struct Twice(UNet);
    impl cssc::nn::module::Module for Twice {
        fn visit<'a>(&'a self, f: &mut dyn FnMut(cssc::nn::module::Item<'a>)) {
            self.0.visit(f);
            self.0.visit(f);
        }
    }
    let twice = Twice(UNet::new(ctx, 3, 2, 4, 1, 8).unwrap());
    assert!(checkpoint::save(ctx, &path, &twice, &[], None).is_err());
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
    let e = checkpoint::load(ctx, &path, &net, &[], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a safetensors file"), "{e}");
    // and a missing tensor is named
    std::fs::write(&path, &good).unwrap();
    let deeper = UNet::new(ctx, 3, 2, 4, 2, 8).unwrap();
    let e = checkpoint::load(ctx, &path, &deeper, &[], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("enc2.conv.weight: missing from the file"), "{e}");
}
