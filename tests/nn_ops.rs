//! The tape's ops that the networks add (broadcasting arithmetic, softmax, batched products,
//! gather, masking, the pointwise / TV / entropy losses): the GPU forward and the tape's
//! backward against float64 references, and every reference backward against central finite
//! differences; and the tape itself (shared tensors add up their gradients).

mod common;
use common::*;
use cssc::nn::broadcast::BinOp;
use cssc::nn::loss::Pointwise;
use cssc::nn::tape::{Tape, Var};
use cssc::nn::{broadcast_cpu, index_cpu, matmul_cpu, ops, softmax_cpu, Tensor};
use std::sync::Arc;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn close(what: &str, a: &[f32], b: &[f64], tol: f64) {
    let e = rel_l2(a, b);
    assert!(e < tol, "{what}: relative error {e} (tolerance {tol})");
}

type Fwd<'a> = dyn Fn(&[Vec<f64>]) -> Vec<f64> + 'a;
type Back<'a> = dyn Fn(&[Vec<f64>], &[f64]) -> Vec<Vec<f64>> + 'a;

/// Central differences of `sum(f(x) * r)` with respect to every input element, in float64.
fn numeric_grads(f: &Fwd, xs: &[Vec<f64>], r: &[f64]) -> Vec<Vec<f64>> {
    let h = 1e-6;
    let score = |xs: &[Vec<f64>]| -> f64 { f(xs).iter().zip(r).map(|(a, b)| a * b).sum() };
    (0..xs.len())
        .map(|k| {
            (0..xs[k].len())
                .map(|i| {
                    let mut p = xs.to_vec();
                    p[k][i] += h;
                    let up = score(&p);
                    p[k][i] -= 2.0 * h;
                    (up - score(&p)) / (2.0 * h)
                })
                .collect()
        })
        .collect()
}

/// Check one op: GPU forward vs `cpu`, the tape's gradients of `sum(y * r)` vs `cpu_back`, and
/// `cpu_back` vs central differences of `cpu`.
fn check(
    name: &str,
    inputs: &[(Vec<usize>, Vec<f32>)],
    gpu: &dyn Fn(&Tape, &[Var]) -> Var,
    cpu: &Fwd,
    cpu_back: &Back,
) {
    let ctx = ctx();
    let xs64: Vec<Vec<f64>> = inputs.iter().map(|(_, v)| f64s(v)).collect();
    let want = cpu(&xs64);
    let t = Tape::new(ctx);
    let leaves: Vec<Var> = inputs
        .iter()
        .map(|(s, v)| t.leaf(Arc::new(Tensor::from_slice(ctx, s, v).unwrap())))
        .collect();
    let y = gpu(&t, &leaves);
    close(
        &format!("{name} forward"),
        &y.read(ctx).unwrap(),
        &want,
        1e-5,
    );
    let mut rng = Rng::new(99);
    let r: Vec<f32> = rng.fill(want.len(), -1.0, 1.0);
    let rv = Var::constant(Tensor::from_slice(ctx, &y.shape, &r).unwrap());
    let loss = ops::sum_scaled(&t, &ops::mul(&t, &y, &rv).unwrap(), 1.0).unwrap();
    let g = t.backward(&loss).unwrap();
    let r64 = f64s(&r);
    let analytic = cpu_back(&xs64, &r64);
    let numeric = numeric_grads(cpu, &xs64, &r64);
    for k in 0..inputs.len() {
        let got = g.of(&leaves[k]).unwrap().read(ctx).unwrap();
        close(&format!("{name} d/dx{k}"), &got, &analytic[k], 1e-4);
        let err = analytic[k]
            .iter()
            .zip(&numeric[k])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            err < 1e-5,
            "{name}: reference d/dx{k} vs finite differences: {err}"
        );
    }
}

fn rand(rng: &mut Rng, shape: &[usize]) -> (Vec<usize>, Vec<f32>) {
    (shape.to_vec(), rng.fill(shape.iter().product(), -1.0, 1.0))
}

/// The kernel's merged dimensions address the same elements as the full ones.
#[test]
fn broadcast_collapse_keeps_offsets() {
    use cssc::nn::broadcast::{broadcast_shape, collapse, strides};
    use cssc::nn::broadcast_cpu::offset;
    for (a, b, rank) in [
        (vec![2, 3, 4], vec![2, 3, 4], 1),
        (vec![1, 12, 5, 6], vec![1, 12, 5, 6], 1),
        (vec![2, 3, 4, 5], vec![1, 3, 1, 1], 3),
        (vec![2, 3, 4, 5], vec![3, 4, 1], 3),
        (vec![2, 3, 4, 5], vec![1], 1),
        (vec![3, 1, 5], vec![4, 1], 3),
        (vec![1], vec![1], 1),
    ] {
        let out = broadcast_shape(&a, &b).unwrap();
        let (sa, sb) = (strides(&a, &out), strides(&b, &out));
        let (d, ca, cb) = collapse(&out, &sa, &sb);
        assert_eq!(d.len(), rank, "{a:?} {b:?} -> {d:?}");
        assert_eq!(d.iter().product::<usize>(), out.iter().product::<usize>());
        for i in 0..out.iter().product() {
            assert_eq!(
                offset(i, &d, &ca),
                offset(i, &out, &sa),
                "{a:?} {b:?} a at {i}"
            );
            assert_eq!(
                offset(i, &d, &cb),
                offset(i, &out, &sb),
                "{a:?} {b:?} b at {i}"
            );
        }
    }
}

#[test]
fn broadcasting_arithmetic() {
    let mut rng = Rng::new(1);
    for (sa, sb) in [
        (vec![2, 3, 4], vec![2, 3, 4]),
        (vec![2, 3, 4], vec![1]),
        (vec![2, 3, 4, 5], vec![1, 3, 1, 1]),
        (vec![3, 1, 5], vec![4, 1]),
        (vec![1, 4], vec![3, 1]),
        (vec![1, 3, 4, 5], vec![1, 3, 4, 5]),
        (vec![2, 3, 4, 5], vec![3, 4, 1]),
        (vec![2, 1, 4], vec![2, 3, 4]),
    ] {
        for op in [BinOp::Add, BinOp::Sub, BinOp::Mul] {
            let inputs = [rand(&mut rng, &sa), rand(&mut rng, &sb)];
            let (sa2, sb2) = (sa.clone(), sb.clone());
            let cpu = move |x: &[Vec<f64>]| broadcast_cpu::binary(op, &x[0], &sa2, &x[1], &sb2).0;
            let (sa3, sb3) = (sa.clone(), sb.clone());
            let back = move |x: &[Vec<f64>], r: &[f64]| {
                let (_, out) = broadcast_cpu::binary(op, &x[0], &sa3, &x[1], &sb3);
                let (ga, gb) = match op {
                    BinOp::Add => (r.to_vec(), r.to_vec()),
                    BinOp::Sub => (r.to_vec(), r.iter().map(|v| -v).collect()),
                    BinOp::Mul => (
                        broadcast_cpu::binary(op, r, &out, &x[1], &sb3).0,
                        broadcast_cpu::binary(op, r, &out, &x[0], &sa3).0,
                    ),
                };
                vec![
                    broadcast_cpu::reduce_to(&ga, &out, &sa3),
                    broadcast_cpu::reduce_to(&gb, &out, &sb3),
                ]
            };
            check(
                &format!("{op:?} {sa:?} {sb:?}"),
                &inputs,
                &|t, v| match op {
                    BinOp::Add => ops::add(t, &v[0], &v[1]).unwrap(),
                    BinOp::Sub => ops::sub(t, &v[0], &v[1]).unwrap(),
                    BinOp::Mul => ops::mul(t, &v[0], &v[1]).unwrap(),
                },
                &cpu,
                &back,
            );
        }
    }
    // shapes that do not broadcast are refused with both named
    let t = Tape::new(ctx());
    let a = Var::constant(Tensor::zeros(ctx(), &[2, 3]).unwrap());
    let b = Var::constant(Tensor::zeros(ctx(), &[4]).unwrap());
    let e = ops::add(&t, &a, &b).unwrap_err().to_string();
    assert!(e.contains("[2, 3]") && e.contains("[4]"), "{e}");
}

#[test]
fn softmax_and_log_softmax_along_an_axis() {
    let mut rng = Rng::new(2);
    for (shape, axis) in [(vec![2, 5, 3], 1), (vec![4, 7], 1), (vec![3, 2, 6], 2)] {
        for log in [false, true] {
            let mut x = rand(&mut rng, &shape);
            // large logits must not overflow
            x.1[0] = 60.0;
            let s2 = shape.clone();
            let cpu = move |v: &[Vec<f64>]| softmax_cpu::forward(&v[0], &s2, axis, log);
            let s3 = shape.clone();
            let back = move |v: &[Vec<f64>], r: &[f64]| {
                let y = softmax_cpu::forward(&v[0], &s3, axis, log);
                vec![softmax_cpu::backward(&y, r, &s3, axis, log)]
            };
            check(
                &format!("softmax {shape:?} axis {axis} log {log}"),
                &[x],
                &|t, v| {
                    if log {
                        ops::log_softmax(t, &v[0], axis).unwrap()
                    } else {
                        ops::softmax(t, &v[0], axis).unwrap()
                    }
                },
                &cpu,
                &back,
            );
        }
    }
}

#[test]
fn batched_products_with_transposes() {
    let mut rng = Rng::new(3);
    // tiles of 4x4 outputs: edges in both dimensions, one dimension under a tile, n = 1
    let shapes = [(2, 5, 3, 6), (1, 3, 9, 13), (2, 7, 4, 1)];
    let cases = [(false, false), (true, false), (false, true), (true, true)];
    for ((b, m, k, n), (ta, tb)) in shapes
        .into_iter()
        .flat_map(|s| cases.into_iter().map(move |c| (s, c)))
    {
        let sa = if ta { vec![b, k, m] } else { vec![b, m, k] };
        let sb = if tb { vec![b, n, k] } else { vec![b, k, n] };
        let inputs = [rand(&mut rng, &sa), rand(&mut rng, &sb)];
        let (sa2, sb2) = (sa.clone(), sb.clone());
        let cpu = move |x: &[Vec<f64>]| matmul_cpu::bmm(&x[0], &sa2, &x[1], &sb2, ta, tb);
        let (sa3, sb3) = (sa.clone(), sb.clone());
        let cpu2 = cpu.clone();
        let back = move |x: &[Vec<f64>], r: &[f64]| {
            // through the closed forms' independent check: finite differences of the reference
            let _ = (&sa3, &sb3);
            numeric_grads(&cpu2, x, r)
        };
        check(
            &format!("bmm {b}x{m}x{k}x{n} ta {ta} tb {tb}"),
            &inputs,
            &|t, v| ops::matmul(t, &v[0], &v[1], ta, tb).unwrap(),
            &cpu,
            &back,
        );
    }
}

#[test]
fn gather_argmax_and_masked_fill() {
    let ctx = ctx();
    let mut rng = Rng::new(4);
    let (rows, cols) = (6, 5);
    let x = rand(&mut rng, &[rows, cols]);
    let idx: Vec<usize> = (0..rows).map(|r| (r * 3) % cols).collect();
    let idx_t = Tensor::from_slice(
        ctx,
        &[rows],
        &idx.iter().map(|&i| i as f32).collect::<Vec<_>>(),
    )
    .unwrap();
    let i2 = idx.clone();
    let cpu = move |v: &[Vec<f64>]| index_cpu::gather(&v[0], cols, &i2);
    let i3 = idx.clone();
    let back = move |_: &[Vec<f64>], r: &[f64]| vec![index_cpu::scatter(r, cols, &i3)];
    check(
        "gather",
        std::slice::from_ref(&x),
        &|t, v| ops::gather(t, &v[0], &idx_t).unwrap(),
        &cpu,
        &back,
    );
    let am = ops::argmax(ctx, &Tensor::from_slice(ctx, &x.0, &x.1).unwrap()).unwrap();
    let want: Vec<f32> = index_cpu::argmax(&f64s(&x.1), cols)
        .iter()
        .map(|&i| i as f32)
        .collect();
    assert_eq!(am.read(ctx).unwrap(), want);
    // used views' logits masked: filled entries get the value and no gradient
    let used: Vec<f32> = (0..rows * cols)
        .map(|i| (i % 4 == 0) as u8 as f32)
        .collect();
    let mask = Tensor::from_slice(ctx, &[rows, cols], &used).unwrap();
    let u2 = used.clone();
    let cpu = move |v: &[Vec<f64>]| {
        v[0].iter()
            .zip(&u2)
            .map(|(&x, &m)| if m != 0.0 { -50.0 } else { x })
            .collect()
    };
    let u3 = used.clone();
    let back = move |_: &[Vec<f64>], r: &[f64]| {
        vec![r
            .iter()
            .zip(&u3)
            .map(|(&g, &m)| if m != 0.0 { 0.0 } else { g })
            .collect()]
    };
    check(
        "masked_fill",
        &[x],
        &|t, v| ops::masked_fill(t, &v[0], &mask, -50.0).unwrap(),
        &cpu,
        &back,
    );
}

/// The scalar losses: GPU value and tape gradient against float64 formulas, which are checked
/// against finite differences.
#[test]
fn pointwise_tv_and_entropy_losses() {
    let ctx = ctx();
    let mut rng = Rng::new(5);
    let (n, c, h, w) = (2, 3, 4, 5);
    let a = rand(&mut rng, &[n, c, h, w]);
    let target = rng.fill(n * c * h * w, -1.0, 1.0);
    let m: Vec<f32> = (0..n * h * w).map(|i| (i % 3 != 0) as u8 as f32).collect();
    let tt = Tensor::from_slice(ctx, &[n, c, h, w], &target).unwrap();
    let mt = Tensor::from_slice(ctx, &[n, 1, h, w], &m).unwrap();
    let (t64, m64) = (f64s(&target), f64s(&m));
    let mask = move |i: usize| m64[(i / (h * w * c)) * h * w + i % (h * w)];
    let msum: f64 = (0..n * c * h * w).map(&mask).sum();
    for f in [Pointwise::L1, Pointwise::Mse, Pointwise::SmoothL1(0.3)] {
        let t2 = t64.clone();
        let mask = mask.clone();
        let cpu = move |v: &[Vec<f64>]| {
            let s: f64 = v[0]
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    let d = x - t2[i];
                    mask(i)
                        * match f {
                            Pointwise::L1 => d.abs(),
                            Pointwise::Mse => d * d,
                            Pointwise::SmoothL1(b) => {
                                let b = b as f64;
                                if d.abs() < b {
                                    0.5 * d * d / b
                                } else {
                                    d.abs() - 0.5 * b
                                }
                            }
                        }
                })
                .sum();
            vec![s / msum]
        };
        let c2 = cpu.clone();
        let back = move |x: &[Vec<f64>], r: &[f64]| numeric_grads(&c2, x, r);
        check(
            &format!("{f:?}"),
            std::slice::from_ref(&a),
            &|t, v| ops::pointwise(t, f, &v[0], &tt, &mt).unwrap(),
            &cpu,
            &back,
        );
    }
    let m64 = f64s(&m);
    let cpu = move |v: &[Vec<f64>]| {
        let x = &v[0];
        let (mut s, mut norm) = (0.0, 0.0);
        for b in 0..n {
            for k in 0..c {
                for y in 0..h {
                    for xx in 0..w {
                        let i = ((b * c + k) * h + y) * w + xx;
                        let mm = m64[(b * h + y) * w + xx];
                        norm += mm;
                        if xx + 1 < w {
                            s += mm * (x[i + 1] - x[i]).abs();
                        }
                        if y + 1 < h {
                            s += mm * (x[i + w] - x[i]).abs();
                        }
                    }
                }
            }
        }
        vec![s / norm]
    };
    let c2 = cpu.clone();
    let back = move |x: &[Vec<f64>], r: &[f64]| numeric_grads(&c2, x, r);
    check(
        "total variation",
        std::slice::from_ref(&a),
        &|t, v| ops::tv(t, &v[0], &mt).unwrap(),
        &cpu,
        &back,
    );
    let z = rand(&mut rng, &[4, 6]);
    let cpu = |v: &[Vec<f64>]| {
        let p = softmax_cpu::forward(&v[0], &[4, 6], 1, false);
        let lp = softmax_cpu::forward(&v[0], &[4, 6], 1, true);
        vec![-p.iter().zip(&lp).map(|(a, b)| a * b).sum::<f64>() / 4.0]
    };
    let back = |x: &[Vec<f64>], r: &[f64]| numeric_grads(&cpu, x, r);
    check(
        "entropy",
        &[z],
        &|t, v| ops::entropy(t, &v[0], 1).unwrap(),
        &cpu,
        &back,
    );
}

/// A tensor used twice gets the sum of both gradients; untracked inputs get none; an
/// inference tape records nothing.
#[test]
fn tape_adds_up_shared_uses_and_inference_records_nothing() {
    let ctx = ctx();
    let x0 = vec![0.5f32, -1.0, 2.0];
    let t = Tape::new(ctx);
    let x = t.leaf(Arc::new(Tensor::from_slice(ctx, &[3], &x0).unwrap()));
    let c = Var::constant(Tensor::from_slice(ctx, &[3], &[3.0, 3.0, 3.0]).unwrap());
    // L = sum(x * x + c * x) -> dL/dx = 2x + c
    let sq = ops::mul(&t, &x, &x).unwrap();
    let lin = ops::mul(&t, &c, &x).unwrap();
    let l = ops::sum_scaled(&t, &ops::add(&t, &sq, &lin).unwrap(), 1.0).unwrap();
    let before = t.len();
    let g = t.backward(&l).unwrap();
    assert!(before >= 5);
    let gx = g.of(&x).unwrap().read(ctx).unwrap();
    assert_eq!(gx, vec![4.0, 1.0, 7.0]);
    assert!(g.of(&c).is_none());
    let t = Tape::inference(ctx);
    let x = t.leaf(Arc::new(Tensor::from_slice(ctx, &[3], &x0).unwrap()));
    let y = ops::mul(&t, &x, &x).unwrap();
    assert!(t.is_empty() && !y.is_tracked());
    assert!(t
        .backward(&ops::mean(&Tape::inference(ctx), &y).unwrap())
        .is_err());
}

/// The mask passes (`x m`, the fill and its gradient) over planes of a multiple of 4 values
/// (the vec4 kernel) and of other sizes, with masks of one channel and of every channel.
#[test]
fn mask_passes_on_any_plane() {
    let ctx = ctx();
    let mut rng = Rng::new(5);
    for (shape, mc) in [
        ([2, 3, 4, 6], 1),
        ([2, 3, 4, 6], 3),
        ([2, 3, 3, 5], 1),
        ([1, 2, 3, 5], 2),
    ] {
        let x = rand(&mut rng, &shape);
        let (n, c, p) = (shape[0], shape[1], shape[2] * shape[3]);
        let m: Vec<f32> = (0..n * mc * p)
            .map(|i| ((i * 7) % 3 != 0) as u8 as f32 * (1.0 + (i % 2) as f32))
            .collect();
        let mask = Tensor::from_slice(ctx, &[n, mc, shape[2], shape[3]], &m).unwrap();
        // the mask per element of x
        let w: Vec<f64> = (0..n * c * p)
            .map(|i| {
                let (b, ch, q) = (i / (c * p), (i / p) % c, i % p);
                m[(b * mc + ch % mc) * p + q] as f64
            })
            .collect();
        let w1 = w.clone();
        let cpu = move |v: &[Vec<f64>]| v[0].iter().zip(&w1).map(|(&x, &k)| x * k).collect();
        let w2 = w.clone();
        let back = move |_: &[Vec<f64>], r: &[f64]| {
            vec![r.iter().zip(&w2).map(|(&g, &k)| g * k).collect()]
        };
        check(
            "masked",
            std::slice::from_ref(&x),
            &|t, v| ops::masked(t, &v[0], &mask).unwrap(),
            &cpu,
            &back,
        );
        let w3 = w.clone();
        let fill = move |v: &[Vec<f64>]| {
            v[0].iter()
                .zip(&w3)
                .map(|(&x, &k)| if k != 0.0 { 2.5 } else { x })
                .collect()
        };
        let keep = move |_: &[Vec<f64>], r: &[f64]| {
            vec![r
                .iter()
                .zip(&w)
                .map(|(&g, &k)| if k != 0.0 { 0.0 } else { g })
                .collect()]
        };
        check(
            "masked_fill",
            std::slice::from_ref(&x),
            &|t, v| ops::masked_fill(t, &v[0], &mask, 2.5).unwrap(),
            &fill,
            &keep,
        );
    }
}
