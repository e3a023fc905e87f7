//! `cssc bench` rows of the NN engine: each convolution shape of the issue as `forward`,
//! `backward_data` and `backward_weight`, with the float64 reference on the same inputs.

use super::conv::{self, ConvSpec};
use super::conv_cpu;
use super::init::Rng;
use super::tensor::Tensor;
use crate::bench::{median_ms, rel_l2, Row};
use crate::gpu::GpuContext;
use anyhow::Result;

/// (row name, layer, batch, input extent)
pub fn conv_shapes() -> Vec<(&'static str, ConvSpec, usize, [usize; 3])> {
    vec![
        ("conv2d_3x3_64_160x120", ConvSpec::conv2d(64, 64, 3, 1, 1, 1), 1, [1, 120, 160]),
        ("conv2d_7x7s2_8to64_640x480", ConvSpec::conv2d(8, 64, 7, 2, 3, 1), 1, [1, 480, 640]),
        ("conv3d_3x3x3_32_60x36x60", ConvSpec::conv3d(32, 32, 3, 1, 1, 1), 1, [60, 36, 60]),
        ("conv3d_3x3x3_dil2_64_60x36x60", ConvSpec::conv3d(64, 64, 3, 1, 2, 2), 1, [60, 36, 60]),
    ]
}

fn rel32(a: &[f32], b: &[f64]) -> f64 {
    rel_l2(a.iter().map(|&v| v as f64), b.iter().copied())
}

/// The convolution rows whose name contains `filter`.
pub fn conv_rows(ctx: &GpuContext, filter: &str, runs: usize, emit: &mut dyn FnMut(Row)) -> Result<()> {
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
        let row = |pass: &str, ms: f64, err: f64| Row {
            kernel: name.into(),
            pass: pass.into(),
            ms,
            gflops: Some(flops / ms / 1e6),
            rel_err: err,
            work: work.clone(),
        };

        let ms = median_ms(runs, || {
            let y = conv::forward(ctx, &s, &x, &w, Some(&b))?;
            ctx.wait()?;
            Ok(y)
        })?;
        let y = conv::forward(ctx, &s, &x, &w, Some(&b))?.read(ctx)?;
        emit(row("forward", ms, rel32(&y, &conv_cpu::forward(&s, n, ie, &xv, &wv, Some(&bv)))));

        let dx = Tensor::empty(ctx, &xs)?;
        let ms = median_ms(runs, || {
            conv::backward_data(ctx, &s, &dy, &w, &dx, false)?;
            ctx.wait()
        })?;
        emit(row("backward_data", ms, rel32(&dx.read(ctx)?, &conv_cpu::backward_data(&s, n, ie, &gv, &wv))));

        let dw = Tensor::empty(ctx, &s.weight_shape())?;
        let db = Tensor::empty(ctx, &[s.out_ch])?;
        let ms = median_ms(runs, || {
            conv::backward_weight(ctx, &s, &x, &dy, &dw, Some(&db), false)?;
            ctx.wait()
        })?;
        let (cw, cb) = conv_cpu::backward_weight(&s, n, ie, &xv, &gv);
        let mut g = dw.read(ctx)?;
        g.extend(db.read(ctx)?);
        emit(row("backward_weight", ms, rel32(&g, &[cw, cb].concat())));
    }
    Ok(())
}
