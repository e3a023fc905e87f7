//! The inpainting stages: labels (with the volume net fixed: its `Dc, Sc` are cached), then
//! depth and color (with the label net fixed too: its probabilities `s_hat` are computed on
//! the fly, in eval mode, for each batch).
//!
//! Losses, over the holes of the splat of `P0` at views around `v0`: the label net's weighted
//! cross-entropy against what each hole should show ([`Target::fill_label`]: the surface's
//! label inside the input's frustum, else empty); the depth net's partial-conv losses (L1 at
//! known pixels x1, at holes with a surface x6, total variation 0.1 over those holes; where
//! `Vc` shows a surface, only holes whose target lies within [`SAME_SURFACE`] of `Dc`: the
//! completion refines `Dc` there, it does not replace it); the
//! color net's L1 (known x1, holes x6), the flow-sampling L1 of the warped known colors in the
//! holes, and total variation 0.1. No perceptual or style loss: no pretrained VGG is at hand.

use super::data::{class_weights, Target};
use super::metrics::{ColorErrors, Confusion, Errors};
use super::stages::{rng_for, Common, Planes, IGNORE};
use super::trainer::Stage;
use super::StageKind;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inpaint::{depth_net, label_net};
use crate::nets::inpaint::{InpaintNet, LABEL_INPUTS};
use crate::nets::inpaint_rgb::rgb_net;
use crate::nets::inpaint_rgb::RgbNet;
use crate::nets::inputs::{self, View, DEPTH_PRE, DEPTH_SCALE};
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::nn::module::Module;
use crate::nn::ops::{self, Pointwise};
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use anyhow::Result;

/// Every plane any inpainting stage needs, for a batch of crops (or one whole view).
pub struct InpaintBatch {
    pub label_x: Planes,
    /// Validity of the partial convolutions (known, or guided by `Vc`).
    pub mask: Planes,
    pub known: Planes,
    pub holes: Planes,
    /// Holes whose pixel shows a surface inside the input's frustum.
    pub fill: Planes,
    /// The holes of `fill` the depth loss judges: those where `Vc` shows no surface, and
    /// those where it shows the target's surface (within [`SAME_SURFACE`] of `Dc`).
    pub depth_fill: Planes,
    /// [`Target::fill_label`] at holes, [`IGNORE`] at known pixels.
    pub labels: Planes,
    pub depth_pre: Planes,
    pub dc: Planes,
    pub color: Planes,
    pub target_depth: Planes,
    pub target_rgb: Planes,
}

impl InpaintBatch {
    pub fn new(n: usize, h: usize, w: usize) -> Self {
        let p = |c: usize| Planes::new(&[n, c, h, w]);
        InpaintBatch {
            label_x: p(LABEL_INPUTS),
            mask: p(1),
            known: p(1),
            holes: p(1),
            fill: p(1),
            depth_fill: p(1),
            labels: Planes::new(&[n, h, w]),
            depth_pre: p(DEPTH_PRE),
            dc: p(1),
            color: p(3),
            target_depth: p(1),
            target_rgb: p(3),
        }
    }

    /// Append one view.
    pub fn push(&mut self, v: &View, gt: &Target) {
        let n = v.pixels();
        self.label_x.data.extend(v.label_input());
        self.mask.data.extend(v.valid_mask());
        self.known.data.extend(v.known_mask());
        self.holes.data.extend(v.holes());
        self.fill
            .data
            .extend((0..n).map(|i| (v.is_hole(i) && gt.fill_label(i) != 0) as u8 as f32));
        self.depth_fill.data.extend((0..n).map(|i| {
            let judged = v.is_hole(i)
                && gt.fill_label(i) != 0
                && (!v.guided(i) || (gt.depth[i] - v.dc[i]).abs() <= SAME_SURFACE);
            judged as u8 as f32
        }));
        self.labels.data.extend((0..n).map(|i| {
            if v.is_hole(i) {
                gt.fill_label(i) as f32
            } else {
                IGNORE as f32
            }
        }));
        self.depth_pre.data.extend(v.depth_pre());
        self.dc.data.extend(v.dc_plane());
        self.color.data.extend(v.color_planes());
        self.target_depth
            .data
            .extend(gt.depth.iter().map(|d| d * DEPTH_SCALE));
        for c in 0..3 {
            self.target_rgb
                .data
                .extend(gt.rgb.iter().map(|p| p[c] as f32 / 255.0));
        }
    }

    /// One whole view as a batch of one.
    pub fn of_view(v: &View, gt: &Target) -> Self {
        let mut b = InpaintBatch::new(1, v.height, v.width);
        b.push(v, gt);
        b
    }
}

/// One of the three inpainting stages.
pub struct InpaintStage {
    kind: StageKind,
    pub c: Common,
    pub label: InpaintNet,
    pub depth: InpaintNet,
    pub rgb: RgbNet,
    weights: Vec<f32>,
}

/// Weighted sum of loss terms on the tape.
pub fn weighted(t: &Tape, terms: &[(f32, &Var)]) -> Result<Var> {
    let mut total: Option<Var> = None;
    for (k, v) in terms {
        let s = ops::scaled(t, v, *k)?;
        total = Some(match total {
            None => s,
            Some(a) => ops::add(t, &a, &s)?,
        });
    }
    Ok(total.expect("at least one term"))
}

/// The inpainting losses of the module docs, given the nets' outputs on a batch.
pub fn label_loss(t: &Tape, z: &Var, b: &InpaintBatch, weights: &[f32]) -> Result<Var> {
    let w = Tensor::from_slice(t.ctx(), &[CHANNELS], weights)?;
    ops::cross_entropy(t, z, &b.labels.tensor(t.ctx())?, &w, IGNORE)
}

/// How far (m) a hole's target depth may lie from `Dc` for the depth loss to count it where
/// `Vc` shows a surface: farther, the target is another surface (a chair in front of the
/// wall `Vc` shows), which the completion keeps `Dc` for and the loss would teach the net to
/// move towards.
pub const SAME_SURFACE: f32 = 0.1;

/// Depth losses: (total, valid L1, hole L1, total variation); the holes are
/// [`InpaintBatch::depth_fill`].
pub fn depth_loss(t: &Tape, out: &Var, b: &InpaintBatch) -> Result<[Var; 4]> {
    let ctx = t.ctx();
    let target = b.target_depth.tensor(ctx)?;
    let fill = b.depth_fill.tensor(ctx)?;
    let valid = ops::pointwise(t, Pointwise::L1, out, &target, &b.known.tensor(ctx)?)?;
    let hole = ops::pointwise(t, Pointwise::L1, out, &target, &fill)?;
    let tv = ops::tv(t, out, &fill)?;
    let total = weighted(t, &[(1.0, &valid), (6.0, &hole), (0.1, &tv)])?;
    Ok([total, valid, hole, tv])
}

/// Color losses: (total, valid L1, hole L1, flow-sampling L1, total variation).
pub fn rgb_loss(
    t: &Tape,
    out: &crate::nets::inpaint_rgb::RgbOut,
    b: &InpaintBatch,
) -> Result<[Var; 5]> {
    let ctx = t.ctx();
    let target = b.target_rgb.tensor(ctx)?;
    let fill = b.fill.tensor(ctx)?;
    let valid = ops::pointwise(t, Pointwise::L1, &out.rgb, &target, &b.known.tensor(ctx)?)?;
    let hole = ops::pointwise(t, Pointwise::L1, &out.rgb, &target, &fill)?;
    let flow = ops::pointwise(t, Pointwise::L1, &out.warped, &target, &fill)?;
    let tv = ops::tv(t, &out.rgb, &fill)?;
    let total = weighted(t, &[(1.0, &valid), (6.0, &hole), (1.0, &flow), (0.1, &tv)])?;
    Ok([total, valid, hole, flow, tv])
}

impl InpaintStage {
    /// `kind` one of the three inpainting stages; the fixed nets come from `fixed`.
    pub fn new(
        ctx: &GpuContext,
        kind: StageKind,
        c: Common,
        seed: u64,
        fixed: &Weights,
    ) -> Result<Self> {
        let size = c.ds.size;
        let label = label_net(ctx, size, seed)?;
        if kind != StageKind::InpaintLabel {
            fixed.load(ctx, NetId::InpaintLabel, &label)?;
        }
        let (_, fill) = c.ds.class_counts()?;
        Ok(InpaintStage {
            kind,
            depth: depth_net(ctx, size, seed ^ 1)?,
            rgb: rgb_net(ctx, size, seed ^ 2)?,
            label,
            weights: class_weights(&fill),
            c,
        })
    }

    /// The label net's probabilities on a batch, as a constant (the label net fixed).
    pub fn s_hat(&self, ctx: &GpuContext, b: &InpaintBatch) -> Result<Var> {
        let t = Tape::inference(ctx);
        let z = self
            .label
            .forward(&t, &b.label_x.var(ctx)?, &b.mask.var(ctx)?)?;
        Ok(ops::softmax(&t, &z, 1)?.detach())
    }

    /// The depth net's output on a batch (depth times [`DEPTH_SCALE`]).
    pub fn depth_out(&self, t: &Tape, b: &InpaintBatch, s_hat: &Var) -> Result<Var> {
        let ctx = t.ctx();
        let x = ops::cat(t, &[&b.depth_pre.var(ctx)?, s_hat, &b.holes.var(ctx)?])?;
        self.depth.forward(t, &x, &b.mask.var(ctx)?)
    }

    /// The color net's outputs on a batch.
    pub fn rgb_out(
        &self,
        t: &Tape,
        b: &InpaintBatch,
        s_hat: &Var,
    ) -> Result<crate::nets::inpaint_rgb::RgbOut> {
        let ctx = t.ctx();
        let guide = ops::cat(t, &[&b.dc.var(ctx)?, s_hat, &b.holes.var(ctx)?])?;
        self.rgb
            .forward(t, &b.color.var(ctx)?, &guide, &b.known.var(ctx)?)
    }
}

impl Stage for InpaintStage {
    type Batch = InpaintBatch;

    fn kind(&self) -> StageKind {
        self.kind
    }

    fn nets(&self) -> Vec<(NetId, &dyn Module)> {
        match self.kind {
            StageKind::InpaintLabel => vec![(NetId::InpaintLabel, &self.label)],
            StageKind::InpaintDepth => vec![(NetId::InpaintDepth, &self.depth)],
            _ => vec![(NetId::InpaintRgb, &self.rgb)],
        }
    }

    fn batches(&self, seed: u64) -> Box<dyn Fn(u64) -> Result<InpaintBatch> + Send> {
        let c = self.c.clone();
        Box::new(move |step| {
            let (cw, ch) = c.crop;
            let mut b = InpaintBatch::new(c.batch, ch, cw);
            for slot in 0..c.batch {
                let mut rng = rng_for(seed, step, slot as u64);
                let (i, k, r, flip) = c.pick(&mut rng);
                let s = c.ds.view_sample(i, k, true)?;
                b.push(&s.view.crop(r, flip), &s.gt.crop(c.ds.view.0, r, flip));
            }
            Ok(b)
        })
    }

    fn loss(&self, t: &Tape, b: &InpaintBatch) -> Result<(Var, Vec<(&'static str, Var)>)> {
        let ctx = t.ctx();
        match self.kind {
            StageKind::InpaintLabel => {
                let z = self
                    .label
                    .forward(t, &b.label_x.var(ctx)?, &b.mask.var(ctx)?)?;
                let ce = label_loss(t, &z, b, &self.weights)?;
                Ok((ce.clone(), vec![("ce", ce)]))
            }
            StageKind::InpaintDepth => {
                let s = self.s_hat(ctx, b)?;
                let [total, valid, hole, tv] = depth_loss(t, &self.depth_out(t, b, &s)?, b)?;
                Ok((total, vec![("valid", valid), ("hole", hole), ("tv", tv)]))
            }
            _ => {
                let s = self.s_hat(ctx, b)?;
                let [total, valid, hole, flow, tv] = rgb_loss(t, &self.rgb_out(t, b, &s)?, b)?;
                Ok((
                    total,
                    vec![("valid", valid), ("hole", hole), ("flow", flow), ("tv", tv)],
                ))
            }
        }
    }

    fn validate(&self, ctx: &GpuContext) -> Result<Vec<(String, f64)>> {
        let f = self.figures(ctx, &self.c.val_views())?;
        Ok(match self.kind {
            StageKind::InpaintLabel => vec![
                ("acc".into(), f.labels.accuracy()),
                ("miou".into(), f.labels.mean_iou()),
            ],
            StageKind::InpaintDepth => vec![
                ("l1_m".into(), f.depth.l1()),
                ("rmse_m".into(), f.depth.rmse()),
            ],
            _ => vec![
                ("l1".into(), f.color.err.l1()),
                ("psnr".into(), f.color.err.psnr()),
                ("ssim".into(), f.color.ssim()),
            ],
        })
    }
}

/// The figures of the inpainting nets over whole views, in the holes.
#[derive(Default)]
pub struct InpaintFigures {
    /// Labels at holes (truth: [`Target::fill_label`]).
    pub labels: Confusion,
    /// Depth (m) at holes with a surface.
    pub depth: Errors,
    pub color: ColorErrors,
}

impl InpaintStage {
    /// Run the stage's net(s) on whole views and gather the figures of its kind.
    pub fn figures(&self, ctx: &GpuContext, views: &[(usize, usize)]) -> Result<InpaintFigures> {
        let mut f = InpaintFigures::default();
        for &(i, k) in views {
            let s = self.c.ds.view_sample(i, k, true)?;
            let b = InpaintBatch::of_view(&s.view, &s.gt);
            let n = s.view.pixels();
            let t = Tape::inference(ctx);
            let fill: Vec<bool> = b.fill.data.iter().map(|&x| x > 0.5).collect();
            match self.kind {
                StageKind::InpaintLabel => {
                    let z = self
                        .label
                        .forward(&t, &b.label_x.var(ctx)?, &b.mask.var(ctx)?)?
                        .read(ctx)?;
                    let pred = inputs::argmax_planes(&z, CHANNELS, 0);
                    for (p, &l) in pred.iter().enumerate().take(n) {
                        if s.view.is_hole(p) {
                            f.labels.add(s.gt.fill_label(p), l);
                        }
                    }
                }
                StageKind::InpaintDepth => {
                    let sh = self.s_hat(ctx, &b)?;
                    let d = self.depth_out(&t, &b, &sh)?.read(ctx)?;
                    for p in (0..n).filter(|&p| fill[p]) {
                        f.depth.add(d[p] / DEPTH_SCALE, s.gt.depth[p]);
                    }
                }
                _ => {
                    let sh = self.s_hat(ctx, &b)?;
                    let c = self.rgb_out(&t, &b, &sh)?.rgb.read(ctx)?;
                    let pred: Vec<[f32; 3]> =
                        (0..n).map(|p| [c[p], c[n + p], c[2 * n + p]]).collect();
                    let truth: Vec<[f32; 3]> =
                        s.gt.rgb
                            .iter()
                            .map(|q| q.map(|x| x as f32 / 255.0))
                            .collect();
                    f.color
                        .add(&pred, &truth, &fill, s.view.width, s.view.height);
                }
            }
        }
        Ok(f)
    }
}
