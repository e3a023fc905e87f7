//! `cssc bench` rows of the NN engine: each convolution shape of the issue as `forward`,
//! `backward_data` and `backward_weight`, with the float64 reference on the same inputs.

use super::conv::{self, ConvSpec};
use super::conv_cpu;
use super::tensor::Tensor;
use crate::gpu::bench::{rel_l2, timing, Row, Timing};
use crate::gpu::kernels;
use crate::gpu::GpuContext;
use crate::rng::Rng;
use anyhow::Result;

/// (row name, layer, batch, input extent)
pub fn conv_shapes() -> Vec<(&'static str, ConvSpec, usize, [usize; 3])> {
    use ConvSpec as S;
    vec![
        (
            "conv2d_3x3_64_160x120",
            S::conv2d(64, 64, 3, 1, 1, 1),
            1,
            [1, 120, 160],
        ),
        (
            "conv2d_7x7s2_8to64_640x480",
            S::conv2d(8, 64, 7, 2, 3, 1),
            1,
            [1, 480, 640],
        ),
        (
            "conv3d_3x3x3_32_60x36x60",
            S::conv3d(32, 32, 3, 1, 1, 1),
            1,
            [60, 36, 60],
        ),
        (
            "conv3d_3x3x3_dil2_64_60x36x60",
            S::conv3d(64, 64, 3, 1, 2, 2),
            1,
            [60, 36, 60],
        ),
    ]
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn rel32(a: &[f32], b: &[f64]) -> f64 {
    rel_l2(a.iter().map(|&v| v as f64), b.iter().copied())
}

/// The convolution rows whose name contains `filter` (a [`crate::gpu::bench::Suite`]).
pub fn conv_rows(
    ctx: &GpuContext,
    filter: &str,
    runs: usize,
    emit: &mut dyn FnMut(Row),
) -> Result<()> {
    for (name, s, n, ie) in conv_shapes() {
        if !name.contains(filter) {
            continue;
        }
        let oe = s.out_dims(ie)?;
        let mut rng = Rng::new(7);
        let xs = s.shape(n, s.in_ch, ie);
        let ys = s.shape(n, s.out_ch, oe);
        let xv = rng.fill(xs.iter().product(), -1.0, 1.0);
        let wv = rng.fill(s.weight_shape().iter().product(), -0.1, 0.1);
        let bv = rng.fill(s.out_ch, -0.1, 0.1);
        let gv = rng.fill(ys.iter().product(), -1.0, 1.0);
        let x = Tensor::from_slice(ctx, &xs, &xv)?;
        let w = Tensor::from_slice(ctx, &s.weight_shape(), &wv)?;
        let b = Tensor::from_slice(ctx, &[s.out_ch], &bv)?;
        let dy = Tensor::from_slice(ctx, &ys, &gv)?;
        let flops = s.flops(n, oe);
        let work = format!("{:?} -> {:?}", xs, ys);
        let row = |pass: &str, t: Timing, err: f64| Row {
            kernel: name.into(),
            pass: pass.into(),
            ms: t.ms,
            device_ms: t.device_ms,
            gflops: Some(flops / t.ms / 1e6),
            rel_err: Some(err),
            work: work.clone(),
        };

        let t = timing(runs, || {
            let y = conv::forward(ctx, &s, &x, &w, Some(&b))?;
            ctx.wait()?;
            Ok(y)
        })?;
        let y = conv::forward(ctx, &s, &x, &w, Some(&b))?.read(ctx)?;
        emit(row(
            "forward",
            t,
            rel32(&y, &conv_cpu::forward(&s, n, ie, &xv, &wv, Some(&bv))),
        ));

        let dx = Tensor::empty(ctx, &xs)?;
        let t = timing(runs, || {
            conv::backward_data(ctx, &s, &dy, &w, &dx, false)?;
            ctx.wait()
        })?;
        emit(row(
            "backward_data",
            t,
            rel32(
                &dx.read(ctx)?,
                &conv_cpu::backward_data(&s, n, ie, &gv, &wv),
            ),
        ));

        let dw = Tensor::empty(ctx, &s.weight_shape())?;
        let db = Tensor::empty(ctx, &[s.out_ch])?;
        let t = timing(runs, || {
            conv::backward_weight(ctx, &s, &x, &dy, &dw, Some(&db), false)?;
            ctx.wait()
        })?;
        let (cw, cb) = conv_cpu::backward_weight(&s, n, ie, &xv, &gv);
        let mut g = dw.read(ctx)?;
        g.extend(db.read(ctx)?);
        emit(row("backward_weight", t, rel32(&g, &[cw, cb].concat())));
    }
    Ok(())
}

/// Partial convolution, grid sampling and the arithmetic ceiling rows whose name contains
/// `filter` (a [`crate::gpu::bench::Suite`]).
pub fn other_rows(
    ctx: &GpuContext,
    filter: &str,
    runs: usize,
    emit: &mut dyn FnMut(Row),
) -> Result<()> {
    use super::{grid_sample, grid_sample_cpu, pconv, pconv_cpu};
    let name = "pconv2d_7x7s2_4to64_224x224";
    if name.contains(filter) {
        // the first layer of a partial-conv inpainting U-Net on an RGB-D view with holes
        let s = ConvSpec::conv2d(4, 64, 7, 2, 3, 1);
        let (n, h, w) = (1, 224, 224);
        let ie = [1, h, w];
        let oe = s.out_dims(ie)?;
        let mut rng = Rng::new(9);
        let xv = rng.fill(n * 4 * h * w, -1.0, 1.0);
        let mv: Vec<f32> = (0..n * h * w)
            .map(|i| (rng.uniform() < 0.7 || (i / w) % 50 < 10) as u8 as f32)
            .collect();
        let wv = rng.fill(s.weight_shape().iter().product(), -0.1, 0.1);
        let bv = rng.fill(64, -0.1, 0.1);
        let gv = rng.fill(n * 64 * oe[1] * oe[2], -1.0, 1.0);
        let x = Tensor::from_slice(ctx, &[n, 4, h, w], &xv)?;
        let m = Tensor::from_slice(ctx, &[n, 1, h, w], &mv)?;
        let wt = Tensor::from_slice(ctx, &s.weight_shape(), &wv)?;
        let bt = Tensor::from_slice(ctx, &[64], &bv)?;
        let dy = Tensor::from_slice(ctx, &[n, 64, oe[1], oe[2]], &gv)?;
        let flops = s.flops(n, oe);
        let work = format!(
            "[{n}, 4, {h}, {w}] + mask -> [{n}, 64, {}, {}]",
            oe[1], oe[2]
        );
        let t = timing(runs, || {
            let r = pconv::forward(ctx, &s, &x, &m, &wt, Some(&bt))?;
            ctx.wait()?;
            Ok(r)
        })?;
        let (y, cache) = pconv::forward(ctx, &s, &x, &m, &wt, Some(&bt))?;
        let (cy, _) = pconv_cpu::forward(&s, n, ie, &xv, &mv, &wv, Some(&bv));
        emit(Row {
            kernel: name.into(),
            pass: "forward".into(),
            ms: t.ms,
            device_ms: t.device_ms,
            gflops: Some(flops / t.ms / 1e6),
            rel_err: Some(rel32(&y.read(ctx)?, &cy)),
            work: work.clone(),
        });
        let (dw, db) = (
            Tensor::zeros(ctx, &s.weight_shape())?,
            Tensor::zeros(ctx, &[64])?,
        );
        let t = timing(runs, || {
            let r = pconv::backward(ctx, &s, &x, &m, &cache, &wt, &dy, &dw, Some(&db), true)?;
            ctx.wait()?;
            Ok(r)
        })?;
        let (dw, db) = (
            Tensor::zeros(ctx, &s.weight_shape())?,
            Tensor::zeros(ctx, &[64])?,
        );
        let dx = pconv::backward(ctx, &s, &x, &m, &cache, &wt, &dy, &dw, Some(&db), true)?
            .expect("asked for");
        let (cdx, cdw, cdb) = pconv_cpu::backward(&s, n, ie, &xv, &mv, &wv, &gv);
        let got = [dx.read(ctx)?, dw.read(ctx)?, db.read(ctx)?].concat();
        emit(Row {
            kernel: name.into(),
            pass: "backward".into(),
            ms: t.ms,
            device_ms: t.device_ms,
            gflops: Some(2.0 * flops / t.ms / 1e6),
            rel_err: Some(rel32(&got, &[cdx, cdw, cdb].concat())),
            work,
        });
    }
    let name = "grid_sample_64ch_224x224";
    if name.contains(filter) {
        let (n, c, h, w) = (1, 64, 224, 224);
        let mut rng = Rng::new(10);
        let xv = rng.fill(n * c * h * w, -1.0, 1.0);
        // an appearance flow: the identity grid shifted by a smooth sub-pixel displacement that
        // keeps sample points off pixel centres (where the bilinear gradient jumps and float32
        // and float64 could pick different sides)
        let gv: Vec<f32> = (0..n * h * w)
            .flat_map(|i| {
                let (yy, xx) = ((i / w) as f32, (i % w) as f32);
                let dx = 0.37 + 0.1 * (yy * 0.05).sin();
                let dy = 0.61 + 0.1 * (xx * 0.07).cos();
                [
                    (2.0 * (xx + dx) + 1.0) / w as f32 - 1.0,
                    (2.0 * (yy + dy) + 1.0) / h as f32 - 1.0,
                ]
            })
            .collect();
        let dv = rng.fill(n * c * h * w, -1.0, 1.0);
        let x = Tensor::from_slice(ctx, &[n, c, h, w], &xv)?;
        let g = Tensor::from_slice(ctx, &[n, h, w, 2], &gv)?;
        let dy = Tensor::from_slice(ctx, &[n, c, h, w], &dv)?;
        let work = format!("[{n}, {c}, {h}, {w}] sampled at {h}x{w}");
        let t = timing(runs, || {
            let y = grid_sample::forward(ctx, &x, &g)?;
            ctx.wait()?;
            Ok(y)
        })?;
        let y = grid_sample::forward(ctx, &x, &g)?.read(ctx)?;
        let cy = grid_sample_cpu::forward(&f64s(&xv), &f64s(&gv), n, c, h, w, h, w);
        emit(Row::checked(
            name,
            "forward",
            t,
            rel32(&y, &cy),
            work.clone(),
        ));
        let t = timing(runs, || {
            let r = grid_sample::backward(ctx, &x, &g, &dy)?;
            ctx.wait()?;
            Ok(r)
        })?;
        let (dx, dg) = grid_sample::backward(ctx, &x, &g, &dy)?;
        let (cdx, cdg) =
            grid_sample_cpu::backward(&f64s(&xv), &f64s(&gv), &f64s(&dv), n, c, h, w, h, w);
        let got = [dx.read(ctx)?, dg.read(ctx)?].concat();
        let err = rel32(&got, &[cdx, cdg].concat());
        emit(Row::checked(name, "backward", t, err, work));
    }
    elementwise_rows(ctx, filter, runs, emit)?;
    if "fma_peak".contains(filter) {
        emit(fma_peak(ctx, runs)?);
    }
    Ok(())
}

/// The memory-bound ops a learned completion step runs around its convolutions, at the
/// `tiny` step view (320x240): a same-shape add (the label net's prior), a mask broadcast
/// over 64 channels (general broadcasting) and the partial convolution's mask multiply, each
/// with its GB/s moved (read + written) in the work column.
fn elementwise_rows(
    ctx: &GpuContext,
    filter: &str,
    runs: usize,
    emit: &mut dyn FnMut(Row),
) -> Result<()> {
    use super::broadcast::{self, BinOp};
    use super::{broadcast_cpu, elementwise};
    let (h, w) = (240, 320);
    let cases: [(&str, Vec<usize>, Vec<usize>); 3] = [
        ("add_12x240x320", vec![1, 12, h, w], vec![1, 12, h, w]),
        (
            "mul_64x240x320_by_1x240x320",
            vec![1, 64, h, w],
            vec![1, 1, h, w],
        ),
        ("mask_mul_64x240x320", vec![1, 64, h, w], vec![1, 1, h, w]),
    ];
    for (i, (name, sa, sb)) in cases.into_iter().enumerate() {
        if !name.contains(filter) {
            continue;
        }
        let mut rng = Rng::new(11 + i as u64);
        let av = rng.fill(sa.iter().product(), -1.0, 1.0);
        let bv = rng.fill(sb.iter().product(), -1.0, 1.0);
        let (a, b) = (
            Tensor::from_slice(ctx, &sa, &av)?,
            Tensor::from_slice(ctx, &sb, &bv)?,
        );
        let mask = name.starts_with("mask");
        let op = if name.starts_with("add") {
            BinOp::Add
        } else {
            BinOp::Mul
        };
        let run = || -> Result<Tensor> {
            if mask {
                elementwise::mul_mask(ctx, &a, &b)
            } else {
                broadcast::binary(ctx, op, &a, &b)
            }
        };
        let t = timing(runs, || {
            let y = run()?;
            ctx.wait()?;
            Ok(y)
        })?;
        let (cy, _) = broadcast_cpu::binary(op, &f64s(&av), &sa, &f64s(&bv), &sb);
        let bytes = 4.0 * (2 * av.len() + bv.len()) as f64;
        let pass = if mask { "mul_mask" } else { "binary" };
        emit(Row::checked(
            name,
            pass,
            t,
            rel32(&run()?.read(ctx)?, &cy),
            format!(
                "{sa:?} {op:?} {sb:?}: {:.1} GB/s",
                bytes / (t.device_ms.unwrap_or(t.ms) * 1e6)
            ),
        ));
    }
    Ok(())
}

/// The device's multiply-add rate with no memory traffic (`shaders/peak.wgsl`), checked
/// against the closed form of the recurrence a <- a w + v.
pub fn fma_peak(ctx: &GpuContext, runs: usize) -> Result<Row> {
    use crate::gpu::{at, Groups};
    let (n, iters) = (65536usize, 2048u32);
    let y = Tensor::empty(ctx, &[n])?;
    let run = || -> Result<()> {
        ctx.dispatch(
            kernels::peak::FMA_PEAK,
            &[iters, n as u32, 0, 0],
            &[at(1, &y)],
            Groups::Grid([(n / 64) as u32, 1, 1]),
        )?;
        ctx.wait()
    };
    let t = timing(runs, run)?;
    let got = y.read(ctx)?;
    let w = [0.999f64, 0.998, 0.997, 0.996];
    let want: Vec<f64> = (0..n)
        .map(|i| {
            let s = (i % 1024) as f32 as f64 * 1e-3;
            (0..8)
                .map(|k| {
                    let a0 = s + 0.1 * k as f64;
                    w.iter()
                        .map(|&wc| {
                            wc.powi(iters as i32) * a0
                                + 0.001 * (1.0 - wc.powi(iters as i32)) / (1.0 - wc)
                        })
                        .sum::<f64>()
                })
                .sum()
        })
        .collect();
    Ok(Row {
        kernel: "fma_peak".into(),
        pass: "forward".into(),
        ms: t.ms,
        device_ms: t.device_ms,
        gflops: Some(n as f64 * iters as f64 * 64.0 / t.ms / 1e6),
        rel_err: Some(rel32(&got, &want)),
        work: format!("{n} invocations x {iters} x 32 multiply-adds"),
    })
}
