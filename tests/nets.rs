//! The six networks of the method at their toy sizes: whole-network gradient checks (the
//! tape's backward against central differences of the forward pass, for a sample of parameters
//! and inputs), shapes at the tiny sizes, and checkpoint round trips (parameters and batch-norm
//! statistics; another net or size is refused).

mod common;
use common::*;
use cssc::labels::CHANNELS;
use cssc::nets::inpaint::{depth_net, label_net};
use cssc::nets::inpaint::{
    InpaintConfig, InpaintNet, Prior, DEPTH_INPUTS, LABEL_INPUTS, LABEL_PRIOR,
};
use cssc::nets::inpaint_rgb::{RgbConfig, RgbNet};
use cssc::nets::planner_net::{PlannerConfig, PlannerNet};
use cssc::nets::seg::{SegConfig, SegNet};
use cssc::nets::volume::{
    evidence_codes, evidence_planes, VolumeConfig, VolumeNet, EVIDENCE, NO_POINTS,
};
use cssc::nets::NetId;
use cssc::nets::Size;
use cssc::nn::module::{Forward, Module};
use cssc::nn::tape::{Tape, Var};
use cssc::nn::{checkpoint, Param, Tensor};
use std::sync::Arc;

/// Runs a network on the tape from its inputs (as vars) to one output.
type Run<'a> = dyn Fn(&Tape, &[Var]) -> Var + 'a;

fn tensor(shape: &[usize], data: &[f32]) -> Arc<Tensor> {
    Arc::new(Tensor::from_slice(ctx(), shape, data).unwrap())
}

/// `sum(out * r)` in float64 on the host, and the root of `sum (out * r)^2` (the scale of its
/// rounding: independent float32 errors of the outputs add in quadrature).
fn score(out: &Var, r: &[f32]) -> (f64, f64) {
    let y = out.read(ctx()).unwrap();
    let (s, q) = y.iter().zip(r).fold((0.0, 0.0), |(s, q), (&x, &b)| {
        let v = x as f64 * b as f64;
        (s + v, q + v * v)
    });
    (s, q.sqrt())
}

/// One coordinate to check: (what, analytic derivative, a way to nudge it).
enum Coord<'a> {
    Param(&'a Param, usize),
    Input(usize, usize),
}

/// The tape's gradient of `sum(f(inputs) * r)` against central differences, at the largest
/// analytic derivative among a few random coordinates of each parameter tensor (and of each
/// input marked in `grad_inputs`), so float32 rounding stays far below the derivative.
fn gradient_check(
    name: &str,
    net: &dyn Module,
    inputs: &[Arc<Tensor>],
    grad_inputs: &[bool],
    f: &Run,
) {
    let ctx = ctx();
    let t = Tape::new(ctx);
    let vars: Vec<Var> = inputs
        .iter()
        .zip(grad_inputs)
        .map(|(x, &g)| {
            if g {
                t.leaf(x.clone())
            } else {
                Var::shared(x.clone())
            }
        })
        .collect();
    let out = f(&t, &vars);
    let mut rng = Rng::new(17);
    let r = rng.fill(out.numel(), -1.0, 1.0);
    let rv = Var::constant(Tensor::from_slice(ctx, &out.shape, &r).unwrap());
    let loss =
        cssc::nn::ops::sum_scaled(&t, &cssc::nn::ops::mul(&t, &out, &rv).unwrap(), 1.0).unwrap();
    let grads = t.backward(&loss).unwrap();
    let mut coords: Vec<(Coord, f64)> = Vec::new();
    for p in net.params() {
        let g = grads.param(p).map(|g| g.read(ctx).unwrap());
        let Some(g) = g else { continue };
        let best = (0..8)
            .map(|_| rng.below(g.len() as u64) as usize)
            .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
            .unwrap();
        coords.push((Coord::Param(p, best), g[best] as f64));
    }
    for (k, v) in vars.iter().enumerate().filter(|(k, _)| grad_inputs[*k]) {
        let g = grads.of(v).unwrap().read(ctx).unwrap();
        for _ in 0..3 {
            let best = (0..16)
                .map(|_| rng.below(g.len() as u64) as usize)
                .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
                .unwrap();
            coords.push((Coord::Input(k, best), g[best] as f64));
        }
    }
    assert!(coords.len() >= 4, "{name}: too few coordinates to sample");
    let eval = || {
        let t = Tape::inference(ctx);
        let vars: Vec<Var> = inputs.iter().map(|x| Var::shared(x.clone())).collect();
        score(&f(&t, &vars), &r)
    };
    let mut bad = Vec::new();
    let mut n = 0;
    for (c, an) in &coords {
        let (target, i): (&Tensor, usize) = match c {
            Coord::Param(p, i) => (&p.value, *i),
            Coord::Input(k, i) => (&inputs[*k], *i),
        };
        let mut v = target.read(ctx).unwrap();
        let x0 = v[i];
        let h = 3e-3 * x0.abs().max(0.1);
        v[i] = x0 + h;
        target.write(ctx, &v).unwrap();
        let (up, scale) = eval();
        v[i] = x0 - h;
        target.write(ctx, &v).unwrap();
        let (down, _) = eval();
        v[i] = x0;
        target.write(ctx, &v).unwrap();
        let fd = (up - down) / (2.0 * h as f64);
        // float32 rounding of the outputs (about 1e-6 of each) over the step: a derivative
        // below five times that is not measurable here
        let noise = 1e-6 * scale / h as f64;
        if std::env::var("GC_DEBUG").is_ok() {
            eprintln!("{name} an {an:.3e} fd {fd:.3e} noise {noise:.3e}");
        }
        if fd.abs().max(an.abs()) < 5.0 * noise {
            continue;
        }
        n += 1;
        let what = match c {
            Coord::Param(p, i) => format!("{}[{i}]", p.name),
            Coord::Input(k, i) => format!("input {k}[{i}]"),
        };
        if (fd - an).abs() > 0.05 * fd.abs().max(an.abs()) + 1e-3 {
            bad.push(format!("{what}: tape {an:.5}, finite differences {fd:.5}"));
        }
    }
    assert!(n >= 4, "{name}: only {n} measurable derivatives");
    // a kink (ReLU, max pooling) inside the step may spoil a coordinate or two
    assert!(
        bad.len() * 10 <= n,
        "{name}: {} of {n} derivatives disagree:\n{}",
        bad.len(),
        bad.join("\n")
    );
    eprintln!("{name}: {n} derivatives checked, {} off {bad:?}", bad.len());
}

fn random(rng: &mut Rng, shape: &[usize], lo: f32, hi: f32) -> Arc<Tensor> {
    tensor(shape, &rng.fill(shape.iter().product(), lo, hi))
}

/// Move every parameter off its initial value so every branch carries gradient (attention
/// gains start at 0, as in DANet; biases at toy widths leave ReLUs dead).
fn perturb(net: &dyn Module, rng: &mut Rng) {
    for p in net.params() {
        let v: Vec<f32> = p
            .value
            .read(ctx())
            .unwrap()
            .iter()
            .map(|x| x + rng.range(-0.2, 0.2))
            .collect();
        p.value.write(ctx(), &v).unwrap();
    }
}

fn mask(rng: &mut Rng, n: usize, h: usize, w: usize) -> Arc<Tensor> {
    let m: Vec<f32> = (0..n * h * w)
        .map(|i| (rng.uniform() < 0.7 || i % w < 3) as u8 as f32)
        .collect();
    tensor(&[n, 1, h, w], &m)
}

#[test]
fn segmentation_net_gradients() {
    let mut rng = Rng::new(1);
    let net = SegNet::new(ctx(), SegConfig::new(Size::Toy), 1).unwrap();
    perturb(&net, &mut rng);
    let x = random(&mut rng, &[2, 4, 16, 16], -1.0, 1.0);
    gradient_check("seg", &net, &[x], &[true], &|t, v| {
        net.forward(t, &v[0]).unwrap()
    });
}

#[test]
fn volume_net_gradients() {
    let mut rng = Rng::new(2);
    let c = VolumeConfig::new(Size::Toy);
    let net = VolumeNet::new(ctx(), c.clone(), 2).unwrap();
    perturb(&net, &mut rng);
    let [x, y, z] = c.input;
    let tsdf = random(&mut rng, &[1, 1, x, y, z], -1.0, 1.0);
    let [a, b, d] = c.output();
    let evidence = random(&mut rng, &[1, EVIDENCE, a, b, d], 0.0, 1.0);
    gradient_check("volume", &net, &[tsdf, evidence], &[true, true], &|t, v| {
        net.forward(t, &v[0], &v[1]).unwrap()
    });
}

#[test]
fn label_and_depth_inpainting_net_gradients() {
    let mut rng = Rng::new(3);
    // the method's nets, with their priors
    for (name, cin) in [
        (NetId::InpaintLabel, LABEL_INPUTS),
        (NetId::InpaintDepth, DEPTH_INPUTS),
    ] {
        let net = if name == NetId::InpaintLabel {
            label_net(ctx(), Size::Toy, 3).unwrap()
        } else {
            depth_net(ctx(), Size::Toy, 3).unwrap()
        };
        perturb(&net, &mut rng);
        let x = random(&mut rng, &[2, cin, 16, 16], -1.0, 1.0);
        let m = mask(&mut rng, 2, 16, 16);
        gradient_check(name.file_stem(), &net, &[x, m], &[true, false], &|t, v| {
            net.forward(t, &v[0], &v[1]).unwrap()
        });
    }
}

#[test]
fn rgb_inpainting_net_gradients() {
    let mut rng = Rng::new(4);
    let guide = 1 + CHANNELS + 1;
    let net = RgbNet::new(ctx(), RgbConfig::new(Size::Toy, guide), 4).unwrap();
    perturb(&net, &mut rng);
    let rgb = random(&mut rng, &[1, 3, 16, 16], 0.0, 1.0);
    let g = random(&mut rng, &[1, guide, 16, 16], -1.0, 1.0);
    let m = mask(&mut rng, 1, 16, 16);
    gradient_check(
        "inpaint_rgb",
        &net,
        &[rgb, g, m],
        &[true, true, false],
        &|t, v| net.forward(t, &v[0], &v[1], &v[2]).unwrap().rgb,
    );
}

#[test]
fn planner_nets_gradients() {
    let mut rng = Rng::new(5);
    for dqn in [false, true] {
        let c = PlannerConfig::new(Size::Toy);
        let net = PlannerNet::new(ctx(), c.clone(), dqn, 5).unwrap();
        perturb(&net, &mut rng);
        let a = c.resolution;
        let views = random(&mut rng, &[c.views, c.in_ch, a, a], -1.0, 1.0);
        let used: Vec<f32> = (0..c.views).map(|k| (k % 7 == 0) as u8 as f32).collect();
        let used = Tensor::from_slice(ctx(), &[1, c.views], &used).unwrap();
        gradient_check(net.name(), &net, &[views], &[true], &|t, v| {
            let o = net.forward(t, &v[0], &used).unwrap();
            match o.value {
                // both heads in one output: the policy logits of unused views and the value
                Some(value) => cssc::nn::ops::cat(
                    t,
                    &[
                        &cssc::nn::ops::masked_fill(t, &o.scores, &used, 0.0).unwrap(),
                        &value,
                    ],
                )
                .unwrap(),
                None => cssc::nn::ops::masked_fill(t, &o.scores, &used, 0.0).unwrap(),
            }
        });
    }
}

#[test]
fn tiny_sizes_give_the_method_shapes_and_checkpoints_round_trip() {
    let ctx = ctx();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seg.safetensors");
    let seg = SegNet::new(ctx, SegConfig::new(Size::Tiny), 1).unwrap();
    let x = Var::constant(Tensor::full(ctx, &[1, 4, 240, 320], 0.3).unwrap());
    // a few training-mode passes move the batch-norm statistics off their initial values
    for _ in 0..2 {
        let y = seg.forward(&Tape::inference(ctx), &x).unwrap();
        assert_eq!(y.shape, vec![1, CHANNELS, 240, 320]);
    }
    seg.set_training(false);
    let before = seg
        .forward(&Tape::inference(ctx), &x)
        .unwrap()
        .read(ctx)
        .unwrap();
    let meta = Size::Tiny.meta(NetId::Seg);
    checkpoint::save(ctx, &path, &seg, &meta, None).unwrap();
    let other = SegNet::new(ctx, SegConfig::new(Size::Tiny), 2).unwrap();
    checkpoint::load(ctx, &path, &other, &meta, None).unwrap();
    other.set_training(false);
    let after = other
        .forward(&Tape::inference(ctx), &x)
        .unwrap()
        .read(ctx)
        .unwrap();
    assert_eq!(before, after);
    // another size or another net is refused, naming what does not match
    let e = checkpoint::load(ctx, &path, &other, &Size::Paper.meta(NetId::Seg), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("size \"tiny\", expected size paper"), "{e}");
    let vol = VolumeNet::new(ctx, VolumeConfig::new(Size::Toy), 1).unwrap();
    let e = checkpoint::load(ctx, &path, &vol, &[], None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing from the file") && e.contains("conv1.conv.weight"),
        "{e}"
    );
    // the tiny volume net maps SSCNet's half-resolution box to a quarter of it
    let vc = VolumeConfig::new(Size::Tiny);
    let vnet = VolumeNet::new(ctx, vc.clone(), 1).unwrap();
    let [a, b, c] = vc.input;
    let tsdf = Var::constant(Tensor::full(ctx, &[1, 1, a, b, c], 1.0).unwrap());
    let ev = |shape: &[usize]| Var::constant(Tensor::full(ctx, shape, 0.0).unwrap());
    let t = Tape::inference(ctx);
    let y = vnet
        .forward(&t, &tsdf, &ev(&[1, EVIDENCE, a / 4, b / 4, c / 4]))
        .unwrap();
    assert_eq!(y.shape, vec![1, CHANNELS, a / 4, b / 4, c / 4]);
    // evidence on another grid is refused with both shapes named
    let e = vnet
        .forward(&t, &tsdf, &ev(&[1, EVIDENCE, a / 2, b / 2, c / 2]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("evidence is (N, 12, 30, 18, 30)"), "{e}");
}

#[test]
fn volume_evidence_marks_occupied_voxels_and_their_labels() {
    // three voxels: empty, occupied with label 3, occupied without a label
    let codes = evidence_codes(&[0.0, 1.0, 2.0], &[5.0, 3.0, 0.0]);
    assert_eq!(codes, vec![NO_POINTS, 3, 0]);
    let p = evidence_planes(&codes);
    assert_eq!(p.len(), EVIDENCE * 3);
    assert_eq!(&p[0..3], &[0.0, 1.0, 1.0], "plane 0: occupancy");
    assert_eq!(&p[9..12], &[0.0, 1.0, 0.0], "plane 3: the label");
    assert_eq!(p.iter().sum::<f32>(), 3.0, "nothing else set");
}

#[test]
fn inpainting_priors_add_the_guided_answer_to_the_nets_own() {
    // the same parameters with and without the prior: the difference is the prior alone
    let mut rng = Rng::new(8);
    let (h, w) = (16, 16);
    let n = h * w;
    let x = random(&mut rng, &[1, 30, h, w], 0.0, 1.0);
    let m = mask(&mut rng, 1, h, w);
    let plain = InpaintNet::new(ctx(), InpaintConfig::new(Size::Toy, 30, CHANNELS), 9).unwrap();
    let label = label_net(ctx(), Size::Toy, 9).unwrap();
    assert_eq!(label.config.prior, Prior::Labels { sc: CHANNELS + 4 });
    let run = |net: &InpaintNet, x: &Arc<Tensor>, m: &Arc<Tensor>| {
        let t = Tape::inference(ctx());
        let v = net
            .forward(&t, &Var::shared(x.clone()), &Var::shared(m.clone()))
            .unwrap();
        v.read(ctx()).unwrap()
    };
    let xs = x.read(ctx()).unwrap();
    let (a, b) = (run(&plain, &x, &m), run(&label, &x, &m));
    for c in 0..CHANNELS {
        for p in 0..n {
            let sc = xs[(CHANNELS + 4 + c) * n + p];
            let d = b[c * n + p] - a[c * n + p];
            assert!(
                (d - LABEL_PRIOR * sc).abs() < 1e-4,
                "class {c} pixel {p}: {d} vs {sc}"
            );
        }
    }
    // depth: the known depth at known pixels, Dc at guided holes, the rule's fill (channel
    // 5, zero but at unguided holes) at the other holes; nothing of its own when fresh
    let c = DEPTH_INPUTS;
    let x = random(&mut rng, &[1, c, h, w], 0.0, 1.0);
    let mut xs = x.read(ctx()).unwrap();
    let ms = m.read(ctx()).unwrap();
    for p in 0..n {
        let hole = p % 3 == 0;
        xs[(c - 1) * n + p] = hole as u8 as f32;
        if hole {
            xs[p] = 0.0;
        }
        if !hole || ms[p] > 0.5 {
            xs[5 * n + p] = 0.0;
        }
    }
    let x = tensor(&[1, c, h, w], &xs);
    // a fresh depth net's last level is zero: it gives its prior exactly
    let depth = depth_net(ctx(), Size::Toy, 9).unwrap();
    let b = run(&depth, &x, &m);
    for p in 0..n {
        let hole = xs[(c - 1) * n + p] == 1.0;
        let want = if !hole {
            xs[p]
        } else if ms[p] > 0.5 {
            xs[4 * n + p]
        } else {
            xs[5 * n + p]
        };
        let d = b[p];
        assert!((d - want).abs() < 1e-4, "pixel {p}: {d} vs {want}");
    }
}
