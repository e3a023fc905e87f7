//! Convolution layers on the GPU against the float64 reference, and the reference's backward
//! passes against finite differences.

mod common;
use common::*;

use cssc::gpu::GpuContext;
use cssc::nn::conv::{self, ConvSpec};
use cssc::nn::conv_cpu;
use cssc::nn::Tensor;
use cssc::rng::Rng;

fn cases() -> Vec<(ConvSpec, usize, [usize; 3])> {
    vec![
        (ConvSpec::conv2d(3, 5, 3, 1, 1, 1), 2, [1, 9, 11]),
        (ConvSpec::conv2d(4, 17, 7, 2, 3, 1), 1, [1, 20, 23]),
        (ConvSpec::conv2d(5, 6, 3, 3, 0, 2), 2, [1, 13, 14]),
        (ConvSpec::conv2d(2, 3, 1, 1, 0, 1), 3, [1, 4, 5]),
        (ConvSpec::conv2d(40, 20, 5, 1, 2, 1), 1, [1, 8, 7]), // 2 channel parts
        (ConvSpec::conv3d(3, 4, 3, 1, 1, 1), 2, [5, 6, 7]),
        (ConvSpec::conv3d(4, 5, 3, 2, 1, 1), 1, [7, 6, 9]),
        (ConvSpec::conv3d(3, 18, 3, 1, 2, 2), 1, [6, 7, 8]),
        (ConvSpec::conv3d(45, 40, 3, 1, 1, 1), 1, [4, 5, 6]), // parts in both directions
        (ConvSpec::conv3d(80, 6, 3, 1, 1, 1), 1, [3, 4, 5]),  // 8-channel blocks with parts
        // rows of a multiple of 4 values: the row-window kernels (forward_row3, also as the
        // backward_data of these layers, and backward_weight_row3); partial blocks of 8,
        // rows of one block, dilation 2, channel parts, 3-D
        (ConvSpec::conv2d(3, 5, 3, 1, 1, 1), 2, [1, 9, 12]),
        (ConvSpec::conv2d(4, 3, 3, 1, 1, 1), 1, [1, 5, 4]), // an odd height: one row alone
        (ConvSpec::conv2d(2, 3, 3, 1, 1, 1), 2, [1, 1, 8]), // a single row
        (ConvSpec::conv2d(6, 9, 3, 1, 2, 2), 2, [1, 7, 20]),
        (ConvSpec::conv2d(130, 20, 3, 1, 1, 1), 1, [1, 3, 8]), // 2 channel parts forward
        (ConvSpec::conv2d(20, 130, 3, 1, 1, 1), 1, [1, 3, 8]), // 2 parts backward_data
        (ConvSpec::conv3d(45, 40, 3, 1, 1, 1), 1, [4, 5, 8]),
        (ConvSpec::conv3d(5, 7, 3, 1, 2, 2), 1, [6, 5, 16]),
        // several chunks of rows in backward_weight, the last one shorter than its shares
        (ConvSpec::conv2d(3, 20, 3, 1, 1, 1), 2, [1, 9, 128]),
        // rows of other widths over planes of a multiple of 4 values (the row-window forward
        // reading shifted windows): rows of 6, 10 and 30, dilation 2, 3-D as the volume net's
        (ConvSpec::conv2d(3, 5, 3, 1, 1, 1), 2, [1, 6, 6]),
        (ConvSpec::conv2d(4, 18, 3, 1, 2, 2), 1, [1, 6, 10]),
        (ConvSpec::conv3d(5, 7, 3, 1, 1, 1), 1, [4, 3, 30]),
        (ConvSpec::conv3d(6, 4, 3, 1, 2, 2), 2, [2, 6, 30]),
    ]
}

#[test]
fn conv_matches_reference_forward_and_backward() {
    let ctx = GpuContext::shared().unwrap();
    for (s, n, ie) in cases() {
        let oe = s.out_dims(ie).unwrap();
        let mut rng = Rng::new(3);
        let xs = s.shape(n, s.in_ch, ie);
        let ys = s.shape(n, s.out_ch, oe);
        let xv = rng.fill(xs.iter().product(), -1.0, 1.0);
        let wv = rng.fill(s.weight_shape().iter().product(), -0.5, 0.5);
        let bv = rng.fill(s.out_ch, -0.5, 0.5);
        let gv = rng.fill(ys.iter().product(), -1.0, 1.0);
        let x = Tensor::from_slice(ctx, &xs, &xv).unwrap();
        let w = Tensor::from_slice(ctx, &s.weight_shape(), &wv).unwrap();
        let b = Tensor::from_slice(ctx, &[s.out_ch], &bv).unwrap();
        let dy = Tensor::from_slice(ctx, &ys, &gv).unwrap();
        let y = conv::forward(ctx, &s, &x, &w, Some(&b)).unwrap();
        assert_eq!(y.shape, ys);
        let e = rel_l2(
            &y.read(ctx).unwrap(),
            &conv_cpu::forward(&s, n, ie, &xv, &wv, Some(&bv)),
        );
        assert!(e < 1e-5, "{s:?} forward rel err {e}");

        // accumulate onto a known start: dx = 1 + grad
        let dx = Tensor::full(ctx, &xs, 1.0).unwrap();
        conv::backward_data(ctx, &s, &dy, &w, &dx, true).unwrap();
        let want: Vec<f64> = conv_cpu::backward_data(&s, n, ie, &gv, &wv)
            .iter()
            .map(|v| v + 1.0)
            .collect();
        let e = rel_l2(&dx.read(ctx).unwrap(), &want);
        assert!(e < 1e-5, "{s:?} backward_data rel err {e}");
        // with a one-channel mask on the gradient (a partial convolution's input gradient)
        let plane: usize = ie.iter().product();
        let mv: Vec<f32> = (0..n * plane).map(|i| (i % 3) as f32 * 0.75).collect();
        let mask = Tensor::from_slice(ctx, &s.shape(n, 1, ie), &mv).unwrap();
        let dxm = Tensor::full(ctx, &xs, 1.0).unwrap();
        conv::backward_data_masked(ctx, &s, &dy, &w, &dxm, true, Some(&mask)).unwrap();
        let want: Vec<f64> = conv_cpu::backward_data(&s, n, ie, &gv, &wv)
            .iter()
            .enumerate()
            .map(|(k, v)| 1.0 + v * mv[(k / (s.in_ch * plane)) * plane + k % plane] as f64)
            .collect();
        let e = rel_l2(&dxm.read(ctx).unwrap(), &want);
        assert!(e < 1e-5, "{s:?} masked backward_data rel err {e}");

        let dw = Tensor::zeros(ctx, &s.weight_shape()).unwrap();
        let db = Tensor::full(ctx, &[s.out_ch], 2.0).unwrap();
        conv::backward_weight(ctx, &s, &x, &dy, &dw, Some(&db), true).unwrap();
        let (cw, cb) = conv_cpu::backward_weight(&s, n, ie, &xv, &gv);
        let e = rel_l2(&dw.read(ctx).unwrap(), &cw);
        assert!(e < 1e-5, "{s:?} backward_weight rel err {e}");
        let cb2: Vec<f64> = cb.iter().map(|v| v + 2.0).collect();
        let e = rel_l2(&db.read(ctx).unwrap(), &cb2);
        assert!(e < 1e-5, "{s:?} bias grad rel err {e}");
    }
}

/// The reference's gradients against central differences of its forward pass (float64).
#[test]
fn reference_backward_matches_finite_differences() {
    for (s, n, ie) in cases().into_iter().filter(|(s, _, _)| s.in_ch < 10) {
        let oe = s.out_dims(ie).unwrap();
        let mut rng = Rng::new(5);
        let xs = s.shape(n, s.in_ch, ie);
        let ys = s.shape(n, s.out_ch, oe);
        let xv = rng.fill(xs.iter().product(), -1.0, 1.0);
        let wv = rng.fill(s.weight_shape().iter().product(), -0.5, 0.5);
        let gv = rng.fill(ys.iter().product(), -1.0, 1.0);
        // L = sum(g * conv(x, w)) is linear in x and w, so differences with a large step are
        // exact up to rounding; perturb a sample of coordinates of each.
        let loss = |x: &[f32], w: &[f32]| -> f64 {
            conv_cpu::forward(&s, n, ie, x, w, None)
                .iter()
                .zip(&gv)
                .map(|(a, &g)| a * g as f64)
                .sum()
        };
        let dx = conv_cpu::backward_data(&s, n, ie, &gv, &wv);
        let (dw, _) = conv_cpu::backward_weight(&s, n, ie, &xv, &gv);
        let h = 0.25f32;
        for k in 0..12 {
            let i = (k * 7919) % xv.len();
            let (mut a, mut b) = (xv.clone(), xv.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (loss(&a, &wv) - loss(&b, &wv)) / (2.0 * h as f64);
            assert!(
                (fd - dx[i]).abs() < 1e-4 * (1.0 + fd.abs()),
                "{s:?} dx[{i}] {fd} vs {}",
                dx[i]
            );
            let j = (k * 104729) % wv.len();
            let (mut a, mut b) = (wv.clone(), wv.clone());
            a[j] += h;
            b[j] -= h;
            let fd = (loss(&xv, &a) - loss(&xv, &b)) / (2.0 * h as f64);
            assert!(
                (fd - dw[j]).abs() < 1e-4 * (1.0 + fd.abs()),
                "{s:?} dw[{j}] {fd} vs {}",
                dw[j]
            );
        }
    }
}

#[test]
fn conv_refuses_mismatched_shapes() {
    let ctx = GpuContext::shared().unwrap();
    let s = ConvSpec::conv2d(3, 4, 3, 1, 1, 1);
    let x = Tensor::zeros(ctx, &[1, 2, 8, 8]).unwrap();
    let w = Tensor::zeros(ctx, &s.weight_shape()).unwrap();
    let e = conv::forward(ctx, &s, &x, &w, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 input channels"), "{e}");
    let x = Tensor::zeros(ctx, &[1, 3, 8, 8]).unwrap();
    let bad = Tensor::zeros(ctx, &[4, 3, 5, 5]).unwrap();
    let e = conv::forward(ctx, &s, &x, &bad, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("weight should have shape"), "{e}");
    let big = ConvSpec::conv2d(3, 4, 11, 1, 0, 1);
    let w = Tensor::zeros(ctx, &big.weight_shape()).unwrap();
    assert!(conv::forward(ctx, &big, &x, &w, None).is_err());
}

/// The packing kernel runs compiled without bounds checks; its grid (an invocation a row of the
/// channel block) spills whole rows of 65535 workgroups into y, so an operand of more than
/// 65535 x 64 rows has invocations beyond its end. They must not store: a sentinel right after
/// the packed range stays untouched. Blocks of 4 channels: the only ones whose rows cross a
/// grid row within a 128 MiB binding.
#[test]
fn packing_stays_inside_its_range_past_one_grid_row() {
    let ctx = ctx();
    let ocb = 4;
    let rows = 65535 * 64 + 1000;
    let data: Vec<f32> = (0..rows * ocb).map(|i| (i % 9973) as f32).collect();
    let src = Tensor::from_slice(ctx, &[rows, ocb], &data).unwrap();
    let pk = conv::pack_rows(rows, ocb);
    let seg_rows = 16384 / ocb;
    let segs = rows.div_ceil(seg_rows);
    let range = segs * 16384;
    assert!(
        segs * seg_rows > 65535 * 64,
        "the packed rows must cross one grid row"
    );
    let sentinel = 1 << 20;
    let dst = ctx.scratch(((range + sentinel) * 4) as u64);
    ctx.write(&dst, 0, &vec![-7.0f32; range + sentinel]);
    conv::pack_into(ctx, ocb, &src, pk, &dst, 0, segs).unwrap();
    let got: Vec<f32> = ctx.read(&dst, range + sentinel).unwrap();
    assert_eq!(&got[..data.len()], &data[..], "packed rows");
    assert!(
        got[data.len()..range].iter().all(|&v| v == 0.0),
        "padding rows are zero"
    );
    let hit = got[range..].iter().filter(|&&v| v != -7.0).count();
    assert_eq!(hit, 0, "{hit} values written past the packed range");
}
