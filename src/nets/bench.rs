//! `cssc bench` rows of the networks: `net_<name>_<tiny|paper>` with the `forward` pass
//! (inference tape) and `forward_backward` (training tape, mean of the output as the loss,
//! backward), GFLOP/s of the arithmetic kernels, and in the row's work text the parameter count
//! and the activation memory a training forward keeps; `net_step_tiny`, the three inpainting
//! nets of one completion step together at the tiny step resolution; `train_<name>_tiny`, one
//! optimiser step of each stage net at the batch and crop `cssc train` uses, in samples per
//! second and as a share of the same run's `fma_peak`. Paper-size rows run once
//! after the warm-up (they take minutes on a CPU). Whole networks have no CPU reference row
//! (`rel_err` is null); every op they use is checked against its float64 reference by the tests.

use super::inpaint::{InpaintConfig, InpaintNet, DEPTH_INPUTS, LABEL_INPUTS};
use super::inpaint_rgb::{RgbConfig, RgbNet, RGB_GUIDE};
use super::planner_net::{PlannerConfig, PlannerNet};
use super::seg::{SegConfig, SegNet};
use super::volume::{VolumeConfig, VolumeNet, EVIDENCE};
use super::Size;
use crate::gpu::bench::{median_ms, Row};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nn::module::{Forward, Module};
use crate::nn::ops::{add, mean};
use crate::nn::stats;
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use crate::rng::Rng;
use anyhow::Result;
use std::sync::Arc;

/// A network with inputs to run: the forward pass gives one output var.
/// A forward pass from the case's inputs to one output.
type Run = Box<dyn Fn(&Tape, &[Var]) -> Result<Var>>;

struct Case {
    net: Arc<dyn Module>,
    inputs: Vec<Var>,
    run: Run,
}

impl Case {
    fn new<N: Module + 'static>(
        net: N,
        inputs: Vec<Var>,
        run: impl Fn(&N, &Tape, &[Var]) -> Result<Var> + 'static,
    ) -> Case {
        let net = Arc::new(net);
        let n2 = net.clone();
        Case {
            net,
            inputs,
            run: Box::new(move |t, v| run(&n2, t, v)),
        }
    }
}

fn random(ctx: &GpuContext, rng: &mut Rng, shape: &[usize]) -> Result<Var> {
    let n = shape.iter().product();
    Ok(Var::shared(Arc::new(Tensor::from_slice(
        ctx,
        shape,
        &rng.fill(n, 0.0, 1.0),
    )?)))
}

fn mask(ctx: &GpuContext, rng: &mut Rng, n: usize, h: usize, w: usize) -> Result<Var> {
    let m: Vec<f32> = (0..n * h * w)
        .map(|_| (rng.uniform() < 0.8) as u8 as f32)
        .collect();
    Ok(Var::constant(Tensor::from_slice(ctx, &[n, 1, h, w], &m)?))
}

/// A batch size and, for the 2-D nets, the crop (width, height) they train on.
type Shape = (usize, Option<(usize, usize)>);

/// The network `name` at `size` on random inputs: one input at its config's resolution, or
/// `Some(shape)`: a batch, and for the 2-D nets the crop (the planner: `batch` states).
fn case(ctx: &GpuContext, name: &str, size: Size, shape: Option<Shape>) -> Result<Case> {
    let mut rng = Rng::new(3);
    let at = |res: (usize, usize)| shape.map_or((1, res), |s| (s.0, s.1.unwrap_or(res)));
    Ok(match name {
        "seg" => {
            let c = SegConfig::new(size);
            let (n, (w, h)) = at(c.resolution);
            let inputs = vec![random(ctx, &mut rng, &[n, c.in_ch, h, w])?];
            Case::new(SegNet::new(ctx, c, 1)?, inputs, |m, t, v| {
                m.forward(t, &v[0])
            })
        }
        "volume" => {
            let c = VolumeConfig::new(size);
            let [x, y, z] = c.input;
            let [a, b, d] = c.output();
            let (n, _) = at((x, y));
            let inputs = vec![
                random(ctx, &mut rng, &[n, 1, x, y, z])?,
                random(ctx, &mut rng, &[n, EVIDENCE, a, b, d])?,
            ];
            Case::new(VolumeNet::new(ctx, c, 1)?, inputs, |m, t, v| {
                m.forward(t, &v[0], &v[1])
            })
        }
        "inpaint_label" | "inpaint_depth" => {
            let (cin, cout) = if name == "inpaint_label" {
                (LABEL_INPUTS, CHANNELS)
            } else {
                (DEPTH_INPUTS, 1)
            };
            let c = InpaintConfig::new(size, cin, cout);
            let (n, (w, h)) = at(c.resolution);
            let inputs = vec![
                random(ctx, &mut rng, &[n, cin, h, w])?,
                mask(ctx, &mut rng, n, h, w)?,
            ];
            Case::new(InpaintNet::new(ctx, c, 1)?, inputs, |m, t, v| {
                m.forward(t, &v[0], &v[1])
            })
        }
        "inpaint_rgb" => {
            let c = RgbConfig::new(size, RGB_GUIDE);
            let (n, (w, h)) = at(c.refine.resolution);
            let inputs = vec![
                random(ctx, &mut rng, &[n, 3, h, w])?,
                random(ctx, &mut rng, &[n, RGB_GUIDE, h, w])?,
                mask(ctx, &mut rng, n, h, w)?,
            ];
            Case::new(RgbNet::new(ctx, c, 1)?, inputs, |m, t, v| {
                Ok(m.forward(t, &v[0], &v[1], &v[2])?.rgb)
            })
        }
        _ => {
            let c = PlannerConfig::new(size);
            let a = c.resolution;
            let (n, _) = at((a, a));
            let used = Tensor::zeros(ctx, &[n, c.views])?;
            let inputs = vec![random(ctx, &mut rng, &[n * c.views, c.in_ch, a, a])?];
            Case::new(
                PlannerNet::new(ctx, c, false, 1)?,
                inputs,
                move |m, t, v| {
                    let o = m.forward(t, &v[0], &used)?;
                    add(
                        t,
                        &mean(t, &o.scores)?,
                        &mean(t, &o.value.expect("actor-critic"))?,
                    )
                },
            )
        }
    })
}

/// (forward ms, GFLOP/s), (forward+backward ms, GFLOP/s), activation MiB of a training forward.
fn time_case(ctx: &GpuContext, c: &Case, runs: usize) -> Result<[(f64, f64); 2]> {
    let fwd = || -> Result<()> {
        let t = Tape::inference(ctx);
        (c.run)(&t, &c.inputs)?;
        ctx.wait()
    };
    let both = || -> Result<()> {
        let t = Tape::new(ctx);
        let y = (c.run)(&t, &c.inputs)?;
        let loss = mean(&t, &y)?;
        t.backward(&loss)?;
        ctx.wait()
    };
    stats::take();
    let ms_f = median_ms(runs, fwd)?;
    let flops_f = stats::take() / (runs + 1) as f64;
    let ms_b = median_ms(runs, both)?;
    let flops_b = stats::take() / (runs + 1) as f64;
    Ok([(ms_f, flops_f / ms_f / 1e6), (ms_b, flops_b / ms_b / 1e6)])
}

/// Activation memory a training forward keeps (MiB).
fn activations(ctx: &GpuContext, c: &Case) -> Result<f64> {
    ctx.wait()?;
    let before = ctx.pool.live_bytes();
    let t = Tape::new(ctx);
    let y = (c.run)(&t, &c.inputs)?;
    ctx.wait()?;
    let kept = ctx.pool.live_bytes().saturating_sub(before);
    drop((y, t));
    Ok(kept as f64 / (1 << 20) as f64)
}

const NETS: [&str; 6] = [
    "seg",
    "volume",
    "inpaint_label",
    "inpaint_depth",
    "inpaint_rgb",
    "planner",
];

/// The network rows whose name contains `filter` (a [`crate::gpu::bench::Suite`]).
pub fn rows(ctx: &GpuContext, filter: &str, runs: usize, emit: &mut dyn FnMut(Row)) -> Result<()> {
    for size in [Size::Tiny, Size::Paper] {
        for name in NETS {
            let kernel = format!("net_{name}_{}", size.name());
            if !kernel.contains(filter) {
                continue;
            }
            let c = case(ctx, name, size, None)?;
            let runs = if size == Size::Paper { 1 } else { runs };
            let act = activations(ctx, &c)?;
            let shapes: Vec<_> = c.inputs.iter().map(|v| v.shape.clone()).collect();
            let work = format!(
                "{:.2} M parameters, {act:.1} MiB activations (training forward), inputs {shapes:?}",
                c.net.param_count() as f64 / 1e6
            );
            for (pass, (ms, gf)) in ["forward", "forward_backward"]
                .into_iter()
                .zip(time_case(ctx, &c, runs)?)
            {
                emit(Row {
                    kernel: kernel.clone(),
                    pass: pass.into(),
                    ms,
                    device_ms: None,
                    gflops: Some(gf),
                    rel_err: None,
                    work: work.clone(),
                });
            }
        }
    }
    if "net_step_tiny".contains(filter) {
        let cases: Vec<Case> = ["inpaint_label", "inpaint_depth", "inpaint_rgb"]
            .into_iter()
            .map(|n| case(ctx, n, Size::Tiny, None))
            .collect::<Result<_>>()?;
        stats::take();
        let ms = median_ms(runs, || {
            let t = Tape::inference(ctx);
            for c in &cases {
                (c.run)(&t, &c.inputs)?;
            }
            ctx.wait()
        })?;
        let flops = stats::take() / (runs + 1) as f64;
        emit(Row {
            kernel: "net_step_tiny".into(),
            pass: "forward".into(),
            ms,
            device_ms: None,
            gflops: Some(flops / ms / 1e6),
            rel_err: None,
            work: "label, depth and color inpainting at 320x240 (one completion step)".into(),
        });
    }
    if "train_step_unet16_120x160".contains(filter) {
        emit(train_step_unet16(ctx, runs)?);
    }
    train_rows(ctx, filter, runs, emit)
}

/// `train_<net>_tiny`: one optimiser step of each stage net at the batch and crop `cssc train`
/// gives it ([`TRAIN_SHAPES`]) on random inputs: forward, the mean of the output as the loss,
/// backward, Adam, the wait for the device; samples per second and the share of the same
/// run's `fma_peak` in the work text. `CSSC_BENCH_BATCH` multiplies every batch (to measure
/// what larger batches give).
fn train_rows(
    ctx: &GpuContext,
    filter: &str,
    runs: usize,
    emit: &mut dyn FnMut(Row),
) -> Result<()> {
    use crate::nn::optim::Adam;
    let scale: usize =
        match std::env::var("CSSC_BENCH_BATCH") {
            Ok(v) => v.parse().ok().filter(|&k| k > 0).ok_or_else(|| {
                anyhow::anyhow!("CSSC_BENCH_BATCH={v:?}: a positive whole number")
            })?,
            Err(_) => 1,
        };
    let mut peak = None;
    for (name, (batch, crop)) in TRAIN_SHAPES {
        let kernel = format!("train_{name}_tiny");
        if !kernel.contains(filter) {
            continue;
        }
        let peak = match peak {
            Some(p) => p,
            None => *peak.insert(crate::nn::bench::fma_peak(ctx, runs)?.gflops.unwrap_or(0.0)),
        };
        let batch = batch * scale;
        let c = case(ctx, name, Size::Tiny, Some((batch, crop)))?;
        c.net.set_training(true);
        let mut adam = Adam::default();
        stats::take();
        let ms = median_ms(runs, || {
            let t = Tape::new(ctx);
            let y = (c.run)(&t, &c.inputs)?;
            let loss = mean(&t, &y)?;
            let grads = t.backward(&loss)?;
            adam.step(ctx, &c.net.params(), &grads)?;
            ctx.wait()
        })?;
        let gf = stats::take() / (runs + 1) as f64 / ms / 1e6;
        let shapes: Vec<_> = c.inputs.iter().map(|v| v.shape.clone()).collect();
        emit(Row {
            kernel,
            pass: "train_step".into(),
            ms,
            device_ms: None,
            gflops: Some(gf),
            rel_err: None,
            work: format!(
                "{:.2} samples/s, {:.1}% of fma_peak ({peak:.1} GFLOP/s this run); batch {batch}, inputs {shapes:?}",
                batch as f64 * 1e3 / ms,
                100.0 * gf / peak.max(1e-9),
            ),
        });
    }
    Ok(())
}

/// What `cssc train` steps each net on at `tiny` (`cli/train.rs` defaults, the crops of
/// `train::stages::crop_size`; the planner: one A3C segment of `t_max` = 5 states).
pub const TRAIN_SHAPES: [(&str, Shape); 6] = [
    ("seg", (4, Some((160, 128)))),
    ("volume", (1, None)),
    ("inpaint_label", (4, Some((160, 128)))),
    ("inpaint_depth", (4, Some((160, 128)))),
    ("inpaint_rgb", (4, Some((160, 128)))),
    ("planner", (5, None)),
];

/// One training step of the crate's U-Net (base 16, depth 3) on a batch of 4 x 16 channels x
/// 120x160 with an L1 loss and Adam: forward, backward, update, and the wait for the device.
fn train_step_unet16(ctx: &GpuContext, runs: usize) -> Result<Row> {
    use crate::nn::ops::{pointwise, Pointwise};
    use crate::nn::optim::Adam;
    use crate::nn::unet::UNet;
    let (n, c, h, w) = (4, 16, 120, 160);
    let mut rng = Rng::new(1);
    let x = Var::constant(Tensor::from_slice(
        ctx,
        &[n, c, h, w],
        &rng.fill(n * c * h * w, -1.0, 1.0),
    )?);
    let target = Tensor::from_slice(ctx, &[n, 2, h, w], &rng.fill(n * 2 * h * w, -1.0, 1.0))?;
    let mask = Tensor::full(ctx, &[n, 1, h, w], 1.0)?;
    let net = UNet::new(ctx, c, 2, 16, 3, 1)?;
    let mut adam = Adam::default();
    stats::take();
    let ms = median_ms(runs, || {
        let tape = Tape::new(ctx);
        let y = net.forward(&tape, &x)?;
        let loss = pointwise(&tape, Pointwise::L1, &y, &target, &mask)?;
        let grads = tape.backward(&loss)?;
        adam.step(ctx, &net.params(), &grads)?;
        ctx.wait()
    })?;
    let flops = stats::take() / (runs + 1) as f64;
    let params: usize = net.params().iter().map(|p| p.value.numel()).sum();
    Ok(Row {
        kernel: "train_step_unet16_120x160".into(),
        pass: "forward_backward".into(),
        ms,
        device_ms: None,
        gflops: Some(flops / ms / 1e6),
        rel_err: None,
        work: format!(
            "U-Net base 16 depth 3 ({:.2} M parameters), batch 4 x 16 x 120x160, L1 + Adam",
            params as f64 / 1e6
        ),
    })
}
