//! Label, depth and color inpainting by the three nets. The label and depth nets add their
//! priors ([`crate::nets::inpaint::Prior`]): `Sc`'s class to the label logits, `Dc` (and the
//! known depth, and the rule's multi-scale fill at holes `Vc` does not guide) to the depth, so
//! each starts from the volume-guided fill and learns what to change. Only holes where `Vc`
//! shows a surface are filled, and only where the label net gives empty at most
//! [`FILL_EMPTY_MAX`]; the depth net may move their `Dc` by at most [`GUIDED_REFINE`] voxels.
//! The label net's probabilities are kept between the label, depth and color calls of a step.

use crate::cloud::{pack_attr, unpack_attr};
use crate::complete::stages::{Filled, Inpainter, StepView};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inpaint::{depth_net, label_net, InpaintNet};
use crate::nets::inpaint_rgb::{rgb_net, RgbNet};
use crate::nets::inputs::{self, image, View, DEPTH_SCALE};
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::nn::tape::Tape;
use anyhow::{bail, Result};
use std::cell::RefCell;

/// Added to `Dc` at guided holes, in voxels of `Vc` (as
/// [`crate::complete::stages::GuidedInpaint`]'s default: a ray enters a surface voxel before it
/// reaches the surface inside it).
const GUIDED_DEPTH_OFFSET: f32 = 0.5;
/// How far (in voxels of `Vc`) the depth net may move a guided hole's depth from `Dc` plus
/// [`GUIDED_DEPTH_OFFSET`]: the net refines where in the surface voxel the surface lies, it does
/// not move the surface. Chosen on the validation rooms (docs/training.md).
const GUIDED_REFINE: f32 = 0.25;
/// The label net's empty probability above which a guided hole stays open (validation rooms,
/// docs/training.md: "empty is the best class" lost completeness to the rule, a higher limit
/// lost label IoU).
const FILL_EMPTY_MAX: f32 = 0.7;

/// Label, depth and color inpainting by the three nets.
pub struct LearnedInpaint {
    pub label: InpaintNet,
    pub depth: InpaintNet,
    pub rgb: RgbNet,
    /// The step's view and the label net's probabilities, from `label` to `color`.
    state: RefCell<Option<(View, Vec<f32>)>>,
}

/// A step view's maps read back from the GPU.
pub fn read_view(ctx: &GpuContext, v: &StepView) -> Result<View> {
    let n = v.cam.pixels();
    let depth: Vec<f32> = ctx.read_at(v.splat.depth, v.splat.offset as usize, n)?;
    let attr: Vec<u32> = ctx.read_at(v.splat.attr, v.splat.offset as usize, n)?;
    let dc: Vec<f32> = ctx.read_at(v.guide.depth, v.guide.offset as usize, n)?;
    let sc: Vec<f32> = ctx.read_at(
        v.guide.seg,
        v.guide.offset as usize * CHANNELS,
        n * CHANNELS,
    )?;
    let (rgb, label) = attr.iter().map(|&a| unpack_attr(a)).unzip();
    Ok(View {
        width: v.cam.width as usize,
        height: v.cam.height as usize,
        depth,
        rgb,
        label,
        dc,
        sc,
        far: v.far,
    })
}

impl LearnedInpaint {
    pub fn load(ctx: &GpuContext, w: &Weights) -> Result<Self> {
        let label = label_net(ctx, w.size, 0)?;
        w.load(ctx, NetId::InpaintLabel, &label)?;
        let depth = depth_net(ctx, w.size, 0)?;
        w.load(ctx, NetId::InpaintDepth, &depth)?;
        let rgb = rgb_net(ctx, w.size, 0)?;
        w.load(ctx, NetId::InpaintRgb, &rgb)?;
        Ok(LearnedInpaint {
            label,
            depth,
            rgb,
            state: RefCell::new(None),
        })
    }

    /// The label net's class probabilities (C planes) for a view.
    pub fn label_probs(&self, ctx: &GpuContext, v: &View) -> Result<Vec<f32>> {
        let (h, w) = (v.height, v.width);
        let t = Tape::inference(ctx);
        let z = self.label.forward(
            &t,
            &image(ctx, &v.label_input(), h, w)?,
            &image(ctx, &v.valid_mask(), h, w)?,
        )?;
        Ok(inputs::softmax_planes(&z.read(ctx)?, CHANNELS))
    }

    /// The depth net's depth (m) for a view and label probabilities.
    pub fn depth_map(&self, ctx: &GpuContext, v: &View, s_hat: &[f32]) -> Result<Vec<f32>> {
        let (h, w) = (v.height, v.width);
        let t = Tape::inference(ctx);
        let z = self.depth.forward(
            &t,
            &image(ctx, &v.depth_input(s_hat), h, w)?,
            &image(ctx, &v.valid_mask(), h, w)?,
        )?;
        Ok(z.read(ctx)?.iter().map(|d| d / DEPTH_SCALE).collect())
    }

    /// The color net's colors (3 planes in [0, 1]) for a view and label probabilities.
    pub fn color_map(&self, ctx: &GpuContext, v: &View, s_hat: &[f32]) -> Result<Vec<f32>> {
        let (h, w) = (v.height, v.width);
        let (rgb, guide) = v.rgb_input(s_hat);
        let t = Tape::inference(ctx);
        let out = self.rgb.forward(
            &t,
            &image(ctx, &rgb, h, w)?,
            &image(ctx, &guide, h, w)?,
            &image(ctx, &v.known_mask(), h, w)?,
        )?;
        out.rgb.read(ctx)
    }

    fn state(&self) -> Result<std::cell::Ref<'_, (View, Vec<f32>)>> {
        let s = self.state.borrow();
        if s.is_none() {
            bail!("depth or color inpainting asked before the labels of the step");
        }
        Ok(std::cell::Ref::map(s, |s| s.as_ref().expect("checked")))
    }
}

/// Per pixel the class a fill takes: 0 (no fill) but at holes where `Vc` shows a surface and
/// the label net's empty probability is at most [`FILL_EMPTY_MAX`]; there the net's most
/// probable class among those the view already shows (its known pixels' labels; `Sc`'s class
/// where `Vc` shows a surface). In the mean IoU a class that a few filled points bring and the
/// scene lacks counts as a zero: on validation rooms the net's stray classes (a window, a bed)
/// cost more than its corrections. Holes `Vc` does not guide stay open, as the rule leaves them:
/// the net's fills there cost C_0.02 and cd_l1 on the validation rooms (docs/training.md).
fn fill_classes(view: &View, p: &[f32]) -> Vec<u8> {
    let n = view.pixels();
    let mut shown = [false; CHANNELS];
    for i in 0..n {
        if !view.is_hole(i) {
            shown[(view.label[i] as usize).min(CHANNELS - 1)] = true;
        } else if view.guided(i) {
            let sc = &view.sc[i * CHANNELS..(i + 1) * CHANNELS];
            shown[(1..CHANNELS).fold(1, |b, c| if sc[c] > sc[b] { c } else { b })] = true;
        }
    }
    shown[0] = false;
    (0..n)
        .map(|i| {
            if !(view.is_hole(i) && view.guided(i)) || p[i] > FILL_EMPTY_MAX {
                return 0;
            }
            (1..CHANNELS)
                .filter(|&c| shown[c])
                .fold(None, |b: Option<usize>, c| match b {
                    Some(b) if p[b * n + i] >= p[c * n + i] => Some(b),
                    _ => Some(c),
                })
                .unwrap_or(0) as u8
        })
        .collect()
}

impl Inpainter for LearnedInpaint {
    fn name(&self) -> String {
        "partial-conv U-Nets (labels, depth) and appearance-flow color net".into()
    }

    fn label(&self, ctx: &GpuContext, v: &StepView) -> Result<Filled> {
        let view = read_view(ctx, v)?;
        let p = self.label_probs(ctx, &view)?;
        let n = view.pixels();
        let lab = fill_classes(&view, &p);
        let fill: Vec<u32> = lab.iter().map(|&c| (c != 0) as u32).collect();
        let attr: Vec<u32> = (0..n)
            .map(|i| pack_attr([0; 3], if fill[i] == 1 { lab[i] } else { 0 }))
            .collect();
        // the label net's probability of the class each fill took
        let confidence: Vec<f32> = (0..n)
            .map(|i| {
                if fill[i] == 1 {
                    p[lab[i] as usize * n + i]
                } else {
                    0.0
                }
            })
            .collect();
        *self.state.borrow_mut() = Some((view, p));
        Ok(Filled {
            depth: ctx.upload(&vec![0f32; n]),
            attr: ctx.upload(&attr),
            mask: ctx.upload(&fill),
            confidence: ctx.upload(&confidence),
        })
    }

    fn depth(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled> {
        let st = self.state()?;
        let (view, p) = &*st;
        let n = view.pixels();
        let mut mask: Vec<u32> = ctx.read(&f.mask, n)?;
        let d = if mask.contains(&1) {
            self.depth_map(ctx, view, p)?
        } else {
            vec![0.0; n]
        };
        let depth: Vec<f32> = (0..n)
            .map(|i| {
                let d = if view.guided(i) {
                    // where `Vc` shows a surface, the rule's depth moved by at most
                    // GUIDED_REFINE voxels (docs/training.md: a free residual there cost C_0.02)
                    let base = view.dc[i] + GUIDED_DEPTH_OFFSET * v.voxel;
                    base + (d[i] - base).clamp(-GUIDED_REFINE * v.voxel, GUIDED_REFINE * v.voxel)
                } else {
                    d[i]
                };
                if mask[i] == 1 && d > 0.1 && d < v.far {
                    d
                } else {
                    mask[i] = 0;
                    0.0
                }
            })
            .collect();
        Ok(Filled {
            depth: ctx.upload(&depth),
            mask: ctx.upload(&mask),
            ..f
        })
    }

    fn color(&self, ctx: &GpuContext, _v: &StepView, f: Filled) -> Result<Filled> {
        let st = self.state()?;
        let (view, p) = &*st;
        let c = self.color_map(ctx, view, p)?;
        let n = view.pixels();
        let attr: Vec<u32> = ctx.read(&f.attr, n)?;
        let out: Vec<u32> = (0..n)
            .map(|i| {
                let rgb = [0, 1, 2].map(|k| (c[k * n + i].clamp(0.0, 1.0) * 255.0).round() as u8);
                pack_attr(rgb, unpack_attr(attr[i]).1)
            })
            .collect();
        Ok(Filled {
            attr: ctx.upload(&out),
            ..f
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_take_the_best_class_the_view_shows() {
        // pixel 0 known (label 2); pixels 1, 3, 4 holes where Vc shows class 3; pixel 2 an
        // unguided hole; the net prefers class 5 (shown nowhere) at pixels 1 and 2
        let n = 5;
        let mut sc = vec![0.0; n * CHANNELS];
        for i in [1, 3, 4] {
            sc[i * CHANNELS + 3] = 1.0;
        }
        let view = View {
            width: n,
            height: 1,
            depth: vec![2.0, 0.0, 0.0, 0.0, 0.0],
            rgb: vec![[0; 3]; n],
            label: vec![2, 0, 0, 0, 0],
            dc: vec![6.0, 2.5, 6.0, 2.5, 2.5],
            sc,
            far: 6.0,
        };
        let mut p = vec![0.0; CHANNELS * n];
        p[5 * n + 1] = 0.5;
        p[3 * n + 1] = 0.3; // pixel 1: then Sc's class
        p[5 * n + 2] = 0.9; // pixel 2: unguided, never filled
        p[3] = 0.8; // pixel 3: empty above FILL_EMPTY_MAX
        p[2 * n + 3] = 0.2;
        p[4] = 0.6; // pixel 4: empty is the best class but below FILL_EMPTY_MAX
        p[2 * n + 4] = 0.3; // the known label, over Sc's class
        p[3 * n + 4] = 0.1;
        assert_eq!(fill_classes(&view, &p), vec![0, 3, 0, 0, 2]);
    }
}
