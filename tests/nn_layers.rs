//! Every NN layer on the GPU against its float64 reference (forward and backward), and each
//! reference backward pass against central finite differences of its forward pass.

mod common;
use common::*;

use cssc::nn::conv::ConvSpec;
use cssc::nn::elementwise::{self, Activation};
use cssc::nn::ops;
use cssc::nn::optim::Adam;
use cssc::nn::pool::{self, Window};
use cssc::nn::tape::{Tape, Var};
use cssc::nn::{
    batchnorm, batchnorm_cpu, concat, elementwise_cpu, grid_sample, grid_sample_cpu, linear,
    linear_cpu, loss, loss_cpu, optim_cpu, pconv, pconv_cpu, pool_cpu, Param, Tensor,
};
use cssc::rng::Rng;

fn close(what: &str, a: &[f32], b: &[f64], tol: f64) {
    let e = rel_l2(a, b);
    assert!(e < tol, "{what}: relative error {e} (tolerance {tol})");
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn t(shape: &[usize], v: &[f32]) -> Tensor {
    Tensor::from_slice(ctx(), shape, v).unwrap()
}

/// Check `grad` = d/dx sum(g * f(x)) at sampled coordinates by central differences.
fn fd(what: &str, x: &[f64], grad: &[f64], f: impl Fn(&[f64]) -> f64) {
    let h = 1e-6;
    let step = (x.len() / 17).max(1);
    for i in (0..x.len()).step_by(step) {
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[i] += h;
        b[i] -= h;
        let d = (f(&a) - f(&b)) / (2.0 * h);
        assert!(
            (d - grad[i]).abs() < 1e-5 * (1.0 + d.abs()),
            "{what}: d/dx[{i}] finite difference {d} vs {}",
            grad[i]
        );
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Values away from 0 (the kinks of ReLU / L1) and without ties.
fn values(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let v = rng.range(0.05, 1.0);
            if rng.uniform() < 0.5 {
                -v
            } else {
                v
            }
        })
        .collect()
}

#[test]
fn activations() {
    let mut rng = Rng::new(1);
    let x = values(&mut rng, 300);
    let g = values(&mut rng, 300);
    for f in [
        Activation::Relu,
        Activation::LeakyRelu(0.2),
        Activation::Sigmoid,
        Activation::Tanh,
    ] {
        let xt = t(&[3, 100], &x);
        let y = elementwise::act_forward(ctx(), f, &xt).unwrap();
        close(
            &format!("{f:?} forward"),
            &y.read(ctx()).unwrap(),
            &elementwise_cpu::act_forward(f, &f64s(&x)),
            1e-6,
        );
        let dx = elementwise::act_backward(ctx(), f, &xt, &y, &t(&[3, 100], &g)).unwrap();
        let want = elementwise_cpu::act_backward(f, &f64s(&x), &f64s(&g));
        close(
            &format!("{f:?} backward"),
            &dx.read(ctx()).unwrap(),
            &want,
            1e-5,
        );
        fd(&format!("{f:?}"), &f64s(&x), &want, |x| {
            dot(&elementwise_cpu::act_forward(f, x), &f64s(&g))
        });
    }
}

#[test]
fn pooling_and_upsampling() {
    let mut rng = Rng::new(2);
    for (shape, w) in [
        (vec![2, 3, 8, 10], Window::square(2, 2, 0)),
        (vec![1, 2, 9, 7], Window::square(3, 2, 1)),
        (vec![1, 2, 6, 5, 7], Window::cube(3, 2, 1)),
        (vec![2, 1, 4, 4, 6], Window::cube(2, 2, 0)),
        // windows tiling the input: extents they do not divide, a global pool (the planner's)
        (vec![1, 2, 5, 7], Window::square(2, 2, 0)),
        (
            vec![2, 3, 5, 7],
            Window {
                kernel: [1, 5, 7],
                stride: [1, 5, 7],
                pad: [0; 3],
            },
        ),
    ] {
        let (n, c) = (shape[0], shape[1]);
        let e: [usize; 3] = if shape.len() == 4 {
            [1, shape[2], shape[3]]
        } else {
            [shape[2], shape[3], shape[4]]
        };
        let x = values(&mut rng, shape.iter().product());
        let xt = t(&shape, &x);
        let (y, arg) = pool::max_forward(ctx(), &xt, &w).unwrap();
        let (cy, carg) = pool_cpu::max_forward(&f64s(&x), n * c, e, &w);
        close("max pool forward", &y.read(ctx()).unwrap(), &cy, 1e-7);
        let g = values(&mut rng, y.numel());
        let dx = pool::max_backward(ctx(), &shape, &t(&y.shape, &g), &arg, &w).unwrap();
        let want = pool_cpu::max_backward(&f64s(&g), &carg, n * c, e, &w);
        close("max pool backward", &dx.read(ctx()).unwrap(), &want, 1e-7);
        fd("max pool", &f64s(&x), &want, |x| {
            dot(&pool_cpu::max_forward(x, n * c, e, &w).0, &f64s(&g))
        });

        let y = pool::avg_forward(ctx(), &xt, &w).unwrap();
        close(
            "avg pool forward",
            &y.read(ctx()).unwrap(),
            &pool_cpu::avg_forward(&f64s(&x), n * c, e, &w),
            1e-6,
        );
        let dx = pool::avg_backward(ctx(), &shape, &t(&y.shape, &g), &w).unwrap();
        let want = pool_cpu::avg_backward(&f64s(&g), n * c, e, &w);
        close("avg pool backward", &dx.read(ctx()).unwrap(), &want, 1e-6);
        fd("avg pool", &f64s(&x), &want, |x| {
            dot(&pool_cpu::avg_forward(x, n * c, e, &w), &f64s(&g))
        });

        let f = if shape.len() == 4 {
            [1, 2, 3]
        } else {
            [2, 2, 2]
        };
        let y = pool::upsample_forward(ctx(), &xt, f).unwrap();
        close(
            "upsample forward",
            &y.read(ctx()).unwrap(),
            &pool_cpu::upsample_forward(&f64s(&x), n * c, e, f),
            1e-7,
        );
        let g = values(&mut rng, y.numel());
        let dx = pool::upsample_backward(ctx(), &t(&y.shape, &g), f).unwrap();
        assert_eq!(dx.shape, shape);
        let want = pool_cpu::upsample_backward(&f64s(&g), n * c, e, f);
        close("upsample backward", &dx.read(ctx()).unwrap(), &want, 1e-6);
        fd("upsample", &f64s(&x), &want, |x| {
            dot(&pool_cpu::upsample_forward(x, n * c, e, f), &f64s(&g))
        });
    }
}

#[test]
fn view_max_pooling_sends_the_gradient_to_the_arg_max_view() {
    let mut rng = Rng::new(3);
    let (n, v, e) = (2, 3, 40);
    let x = values(&mut rng, n * v * e);
    let (y, arg) = pool::view_max_forward(ctx(), &t(&[n * v, 4, 10], &x), v).unwrap();
    assert_eq!(y.shape, [n, 4, 10]);
    let (cy, carg) = pool_cpu::view_max_forward(&f64s(&x), n, v);
    close("view max forward", &y.read(ctx()).unwrap(), &cy, 1e-7);
    let g = values(&mut rng, n * e);
    let dx = pool::view_max_backward(ctx(), &t(&y.shape, &g), &arg, v).unwrap();
    let want = pool_cpu::view_max_backward(&f64s(&g), &carg, n, v);
    close("view max backward", &dx.read(ctx()).unwrap(), &want, 1e-7);
    fd("view max", &f64s(&x), &want, |x| {
        dot(&pool_cpu::view_max_forward(x, n, v).0, &f64s(&g))
    });
}

#[test]
fn batch_norm_training_and_inference() {
    let mut rng = Rng::new(4);
    let (n, c, p) = (3, 4, 30);
    let x: Vec<f32> = (0..n * c * p)
        .map(|i| rng.range(-1.0, 1.0) * (1.0 + (i / p % c) as f32) + (i / p % c) as f32)
        .collect();
    let gamma = rng.fill(c, 0.5, 1.5);
    let beta = rng.fill(c, -0.5, 0.5);
    let g = rng.fill(n * c * p, -1.0, 1.0);
    let shape = [n, c, 5, 6];
    let running = t(&[2 * c], &[vec![0.0; c], vec![1.0; c]].concat());
    let (gt, bt) = (t(&[c], &gamma), t(&[c], &beta));
    let (y, stats) = batchnorm::forward(
        ctx(),
        &t(&shape, &x),
        &gt,
        &bt,
        &running,
        1e-5,
        0.1,
        true,
        None,
    )
    .unwrap();
    let (cy, mean, inv) =
        batchnorm_cpu::forward(&f64s(&x), n, c, p, &f64s(&gamma), &f64s(&beta), 1e-5);
    close("batch norm forward", &y.read(ctx()).unwrap(), &cy, 1e-5);
    let (dgamma, dbeta) = (
        Tensor::zeros(ctx(), &[c]).unwrap(),
        Tensor::zeros(ctx(), &[c]).unwrap(),
    );
    let dx = batchnorm::backward(
        ctx(),
        &t(&shape, &x),
        &t(&shape, &g),
        &gt,
        &bt,
        &stats,
        &dgamma,
        &dbeta,
        true,
        None,
    )
    .unwrap();
    let (cdx, cdg, cdb) =
        batchnorm_cpu::backward(&f64s(&x), &f64s(&g), n, c, p, &f64s(&gamma), 1e-5);
    close("batch norm dx", &dx.read(ctx()).unwrap(), &cdx, 1e-4);
    close(
        "batch norm dgamma",
        &dgamma.read(ctx()).unwrap(),
        &cdg,
        1e-4,
    );
    close("batch norm dbeta", &dbeta.read(ctx()).unwrap(), &cdb, 1e-5);
    let gg = f64s(&g);
    fd("batch norm", &f64s(&x), &cdx, |x| {
        dot(
            &batchnorm_cpu::forward(x, n, c, p, &f64s(&gamma), &f64s(&beta), 1e-5).0,
            &gg,
        )
    });
    // running statistics moved by momentum 0.1 (unbiased variance), then used in inference
    let m = (n * p) as f64;
    let want_run: Vec<f64> = (0..c)
        .map(|k| 0.1 * mean[k])
        .chain((0..c).map(|k| 0.9 + 0.1 * (1.0 / inv[k].powi(2) - 1e-5) * m / (m - 1.0)))
        .collect();
    close(
        "running statistics",
        &running.read(ctx()).unwrap(),
        &want_run,
        1e-4,
    );
    let (yi, _) = batchnorm::forward(
        ctx(),
        &t(&shape, &x),
        &gt,
        &bt,
        &running,
        1e-5,
        0.1,
        false,
        None,
    )
    .unwrap();
    let want: Vec<f64> = (0..x.len())
        .map(|i| {
            let k = (i / p) % c;
            gamma[k] as f64 * (x[i] as f64 - want_run[k]) / (want_run[c + k] + 1e-5).sqrt()
                + beta[k] as f64
        })
        .collect();
    close(
        "batch norm inference",
        &yi.read(ctx()).unwrap(),
        &want,
        1e-4,
    );
}

/// Batch norm with the activation fused into its passes equals batch norm then the
/// activation (the references composed), forward and backward.
#[test]
fn batch_norm_fused_with_relu_and_leaky_relu() {
    let mut rng = Rng::new(41);
    let (n, c, p) = (2, 3, 20);
    let x = rng.fill(n * c * p, -1.0, 1.0);
    let gamma = rng.fill(c, 0.5, 1.5);
    let beta = rng.fill(c, -0.5, 0.5);
    let g = rng.fill(n * c * p, -1.0, 1.0);
    let shape = [n, c, 4, 5];
    for act in [Activation::Relu, Activation::LeakyRelu(0.2)] {
        let running = t(&[2 * c], &[vec![0.0; c], vec![1.0; c]].concat());
        let (gt, bt) = (t(&[c], &gamma), t(&[c], &beta));
        let xt = t(&shape, &x);
        let (y, stats) =
            batchnorm::forward(ctx(), &xt, &gt, &bt, &running, 1e-5, 0.1, true, Some(act)).unwrap();
        let (pre, _, _) =
            batchnorm_cpu::forward(&f64s(&x), n, c, p, &f64s(&gamma), &f64s(&beta), 1e-5);
        close(
            "fused forward",
            &y.read(ctx()).unwrap(),
            &elementwise_cpu::act_forward(act, &pre),
            1e-5,
        );
        let (dgamma, dbeta) = (
            Tensor::zeros(ctx(), &[c]).unwrap(),
            Tensor::zeros(ctx(), &[c]).unwrap(),
        );
        let dx = batchnorm::backward(
            ctx(),
            &xt,
            &t(&shape, &g),
            &gt,
            &bt,
            &stats,
            &dgamma,
            &dbeta,
            true,
            Some(act),
        )
        .unwrap();
        let gpre = elementwise_cpu::act_backward(act, &pre, &f64s(&g));
        let (cdx, cdg, cdb) =
            batchnorm_cpu::backward(&f64s(&x), &gpre, n, c, p, &f64s(&gamma), 1e-5);
        close("fused dx", &dx.read(ctx()).unwrap(), &cdx, 1e-4);
        close("fused dgamma", &dgamma.read(ctx()).unwrap(), &cdg, 1e-4);
        close("fused dbeta", &dbeta.read(ctx()).unwrap(), &cdb, 1e-4);
    }
}

#[test]
fn linear_layer() {
    let mut rng = Rng::new(5);
    let (n, i, o) = (3, 37, 11);
    let (x, w, b, g) = (
        rng.fill(n * i, -1.0, 1.0),
        rng.fill(o * i, -1.0, 1.0),
        rng.fill(o, -1.0, 1.0),
        rng.fill(n * o, -1.0, 1.0),
    );
    let (xt, wt) = (t(&[n, i], &x), t(&[o, i], &w));
    let y = linear::forward(ctx(), &xt, &wt, Some(&t(&[o], &b))).unwrap();
    close(
        "linear forward",
        &y.read(ctx()).unwrap(),
        &linear_cpu::forward(&f64s(&x), &f64s(&w), Some(&f64s(&b)), n, i, o),
        1e-6,
    );
    let (dw, db) = (
        Tensor::zeros(ctx(), &[o, i]).unwrap(),
        Tensor::zeros(ctx(), &[o]).unwrap(),
    );
    let dx = linear::backward(ctx(), &xt, &wt, &t(&[n, o], &g), &dw, Some(&db)).unwrap();
    let (cdx, cdw, cdb) = linear_cpu::backward(&f64s(&x), &f64s(&w), &f64s(&g), n, i, o);
    close("linear dx", &dx.read(ctx()).unwrap(), &cdx, 1e-6);
    close("linear dw", &dw.read(ctx()).unwrap(), &cdw, 1e-6);
    close("linear db", &db.read(ctx()).unwrap(), &cdb, 1e-6);
    fd("linear x", &f64s(&x), &cdx, |x| {
        dot(&linear_cpu::forward(x, &f64s(&w), None, n, i, o), &f64s(&g))
    });
    fd("linear w", &f64s(&w), &cdw, |w| {
        dot(&linear_cpu::forward(&f64s(&x), w, None, n, i, o), &f64s(&g))
    });
}

#[test]
fn weighted_cross_entropy_with_ignore_label() {
    let mut rng = Rng::new(6);
    let (n, c, p) = (2, 12, 35);
    let z = rng.fill(n * c * p, -3.0, 3.0);
    let labels: Vec<usize> = (0..n * p)
        .map(|i| if i % 7 == 3 { 255 } else { (i * 5) % c })
        .collect();
    let wts = rng.fill(c, 0.2, 2.0);
    let lt: Vec<f32> = labels.iter().map(|&l| l as f32).collect();
    let l = loss::cross_entropy_loss(
        ctx(),
        &t(&[n, c, 5, 7], &z),
        &t(&[n, 5, 7], &lt),
        &t(&[c], &wts),
        255,
    )
    .unwrap();
    let (cl, cg) = loss_cpu::cross_entropy(&f64s(&z), &labels, &f64s(&wts), 255, n, c, p);
    let v = l.value(ctx()).unwrap() as f64;
    assert!((v - cl).abs() < 1e-5 * cl.abs(), "loss {v} vs {cl}");
    close(
        "cross-entropy gradient",
        &l.grad.read(ctx()).unwrap(),
        &cg,
        1e-5,
    );
    fd("cross-entropy", &f64s(&z), &cg, |z| {
        loss_cpu::cross_entropy(z, &labels, &f64s(&wts), 255, n, c, p).0
    });
}

#[test]
fn masked_l1() {
    let mut rng = Rng::new(7);
    let (n, c, p) = (2, 3, 24);
    let a = values(&mut rng, n * c * p);
    let b = rng.fill(n * c * p, -0.01, 0.01);
    let m: Vec<f32> = (0..n * p).map(|i| (i % 3 != 0) as u8 as f32).collect();
    let l = loss::l1_masked(
        ctx(),
        &t(&[n, c, 4, 6], &a),
        &t(&[n, c, 4, 6], &b),
        &t(&[n, 1, 4, 6], &m),
    )
    .unwrap();
    let (cl, cg) = loss_cpu::l1_masked(&f64s(&a), &f64s(&b), &f64s(&m), c, p, 1);
    assert!((l.value(ctx()).unwrap() as f64 - cl).abs() < 1e-5 * cl);
    close("L1 gradient", &l.grad.read(ctx()).unwrap(), &cg, 1e-6);
    fd("L1", &f64s(&a), &cg, |a| {
        loss_cpu::l1_masked(a, &f64s(&b), &f64s(&m), c, p, 1).0
    });
}

#[test]
fn bilinear_grid_sampling() {
    let mut rng = Rng::new(8);
    let (n, c, h, w, ho, wo) = (2, 3, 7, 9, 5, 6);
    let x = rng.fill(n * c * h * w, -1.0, 1.0);
    let grid = rng.fill(n * ho * wo * 2, -1.2, 1.2);
    let g = rng.fill(n * c * ho * wo, -1.0, 1.0);
    let (xt, gt) = (t(&[n, c, h, w], &x), t(&[n, ho, wo, 2], &grid));
    let y = grid_sample::forward(ctx(), &xt, &gt).unwrap();
    close(
        "grid sample forward",
        &y.read(ctx()).unwrap(),
        &grid_sample_cpu::forward(&f64s(&x), &f64s(&grid), n, c, h, w, ho, wo),
        1e-5,
    );
    let (dx, dg) = grid_sample::backward(ctx(), &xt, &gt, &t(&y.shape, &g)).unwrap();
    let (cdx, cdg) =
        grid_sample_cpu::backward(&f64s(&x), &f64s(&grid), &f64s(&g), n, c, h, w, ho, wo);
    close("grid sample dx", &dx.read(ctx()).unwrap(), &cdx, 1e-5);
    close("grid sample dgrid", &dg.read(ctx()).unwrap(), &cdg, 1e-4);
    let gg = f64s(&g);
    fd("grid sample x", &f64s(&x), &cdx, |x| {
        dot(
            &grid_sample_cpu::forward(x, &f64s(&grid), n, c, h, w, ho, wo),
            &gg,
        )
    });
    fd("grid sample grid", &f64s(&grid), &cdg, |gr| {
        dot(
            &grid_sample_cpu::forward(&f64s(&x), gr, n, c, h, w, ho, wo),
            &gg,
        )
    });
}

#[test]
fn partial_convolution_with_mask_update() {
    let mut rng = Rng::new(9);
    for s in [
        ConvSpec::conv2d(3, 5, 3, 1, 1, 1),
        ConvSpec::conv2d(4, 6, 5, 2, 2, 1),
    ] {
        let (n, h, w) = (2, 11, 12);
        let ie = [1, h, w];
        let o = s.out_dims(ie).unwrap();
        let x = rng.fill(n * s.in_ch * h * w, -1.0, 1.0);
        // a hole larger than a window, so some outputs see no valid pixel
        let m: Vec<f32> = (0..n * h * w)
            .map(|i| {
                let (yy, xx) = ((i / w) % h, i % w);
                !(2..9).contains(&yy) || !(1..9).contains(&xx)
            })
            .map(|b| b as u8 as f32)
            .collect();
        let wv = rng.fill(s.weight_shape().iter().product(), -0.5, 0.5);
        let bv = rng.fill(s.out_ch, -0.5, 0.5);
        let (xt, mt, wt, bt) = (
            t(&[n, s.in_ch, h, w], &x),
            t(&[n, 1, h, w], &m),
            t(&s.weight_shape(), &wv),
            t(&[s.out_ch], &bv),
        );
        let (y, cache) = pconv::forward(ctx(), &s, &xt, &mt, &wt, Some(&bt)).unwrap();
        let (cy, cm) = pconv_cpu::forward(&s, n, ie, &x, &m, &wv, Some(&bv));
        close("pconv forward", &y.read(ctx()).unwrap(), &cy, 1e-5);
        let nm = cache.new_mask.read(ctx()).unwrap();
        assert_eq!(nm, cm.iter().map(|&v| v as f32).collect::<Vec<_>>());
        assert!(
            nm.contains(&0.0) && nm.contains(&1.0),
            "the test hole should leave invalid outputs"
        );
        let g = rng.fill(n * s.out_ch * o[1] * o[2], -1.0, 1.0);
        let (dw, db) = (
            Tensor::zeros(ctx(), &s.weight_shape()).unwrap(),
            Tensor::zeros(ctx(), &[s.out_ch]).unwrap(),
        );
        let dx = pconv::backward(
            ctx(),
            &s,
            &xt,
            &mt,
            &cache,
            &wt,
            &t(&y.shape, &g),
            &dw,
            Some(&db),
            true,
        )
        .unwrap()
        .unwrap();
        let (cdx, cdw, cdb) = pconv_cpu::backward(&s, n, ie, &x, &m, &wv, &g);
        close("pconv dx", &dx.read(ctx()).unwrap(), &cdx, 1e-5);
        close("pconv dw", &dw.read(ctx()).unwrap(), &cdw, 1e-5);
        close("pconv db", &db.read(ctx()).unwrap(), &cdb, 1e-5);
        // the reference is linear in x and w: differences of its forward pass, in f32 inputs
        let loss = |xv: &[f32], wv: &[f32]| {
            dot(
                &pconv_cpu::forward(&s, n, ie, xv, &m, wv, None).0,
                &f64s(&g),
            )
        };
        for k in 0..10 {
            let i = (k * 7919) % x.len();
            let (mut a, mut b) = (x.clone(), x.clone());
            a[i] += 0.25;
            b[i] -= 0.25;
            let d = (loss(&a, &wv) - loss(&b, &wv)) / 0.5;
            assert!(
                (d - cdx[i]).abs() < 1e-4 * (1.0 + d.abs()),
                "pconv dx[{i}] {d} vs {}",
                cdx[i]
            );
            let j = (k * 104729) % wv.len();
            let (mut a, mut b) = (wv.clone(), wv.clone());
            a[j] += 0.25;
            b[j] -= 0.25;
            let d = (loss(&x, &a) - loss(&x, &b)) / 0.5;
            assert!(
                (d - cdw[j]).abs() < 1e-4 * (1.0 + d.abs()),
                "pconv dw[{j}] {d} vs {}",
                cdw[j]
            );
        }
    }
}

#[test]
fn concat_and_split_are_inverse() {
    let mut rng = Rng::new(10);
    let a = rng.fill(2 * 3 * 20, -1.0, 1.0);
    let b = rng.fill(2 * 5 * 20, -1.0, 1.0);
    let (at, bt) = (t(&[2, 3, 4, 5], &a), t(&[2, 5, 4, 5], &b));
    let c = concat::concat(ctx(), &[&at, &bt]).unwrap();
    assert_eq!(c.shape, [2, 8, 4, 5]);
    let cv = c.read(ctx()).unwrap();
    assert_eq!(&cv[..60], &a[..60]);
    assert_eq!(&cv[60..160], &b[..100]);
    let parts = concat::split(ctx(), &c, &[3, 5]).unwrap();
    assert_eq!(parts[0].read(ctx()).unwrap(), a);
    assert_eq!(parts[1].read(ctx()).unwrap(), b);
    assert!(concat::concat(ctx(), &[&at, &t(&[2, 1, 4, 4], &[0.0; 32])]).is_err());
}

#[test]
fn adam_and_adamw_with_clipping_match_the_reference() {
    let mut rng = Rng::new(12);
    for (mut a, clip) in [
        (
            Adam {
                lr: 0.01,
                weight_decay: 0.1,
                ..Default::default()
            },
            0.0,
        ),
        (
            Adam {
                max_norm: 0.5,
                ..Adam::adamw(0.02, 0.05)
            },
            0.5,
        ),
    ] {
        let v0 = rng.fill(50, -1.0, 1.0);
        let p = Param::new(ctx(), "p", &[5, 10], &v0).unwrap();
        let (mut cp, mut cm, mut cv) = (f64s(&v0), vec![0.0; 50], vec![0.0; 50]);
        let check = a.settings();
        for step in 1..=3u32 {
            let g = rng.fill(50, -1.0, 1.0);
            // the gradient of sum(p * g) is g
            let tape = Tape::new(ctx());
            let gv = Var::constant(t(&[5, 10], &g));
            let l = ops::sum_scaled(&tape, &ops::mul(&tape, &tape.param(&p), &gv).unwrap(), 1.0)
                .unwrap();
            let grads = tape.backward(&l).unwrap();
            a.step(ctx(), &[&p], &grads).unwrap();
            let norm = g.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
            let scale = if clip > 0.0 {
                (clip / (norm + 1e-6)).min(1.0)
            } else {
                1.0
            };
            optim_cpu::adam_step(&check, step, scale, &mut cp, &f64s(&g), &mut cm, &mut cv);
        }
        close("adam parameters", &p.value.read(ctx()).unwrap(), &cp, 1e-5);
        assert_eq!(a.t, 3);
    }
}

#[test]
fn initialisation_is_deterministic_for_a_seed() {
    let a = cssc::nn::unet::UNet::new(ctx(), 3, 2, 4, 1, 42);
    let b = cssc::nn::unet::UNet::new(ctx(), 3, 2, 4, 1, 42);
    let c = cssc::nn::unet::UNet::new(ctx(), 3, 2, 4, 1, 43);
    let (mut a, mut b, mut c) = (a.unwrap(), b.unwrap(), c.unwrap());
    let read = |n: &mut cssc::nn::unet::UNet| -> Vec<Vec<f32>> {
        use cssc::nn::module::Module;
        n.params()
            .iter()
            .map(|p| p.value.read(ctx()).unwrap())
            .collect()
    };
    let (ra, rb, rc) = (read(&mut a), read(&mut b), read(&mut c));
    assert_eq!(ra, rb);
    assert_ne!(ra, rc);
}
