//! Joint training (the seed's step 4): the volume net and the three inpainting nets together,
//! the 2-D losses back-propagated through the projection layer into the volume net (PBP).
//!
//! How it works: a step takes one training scene and two of its views around `v0` at full
//! resolution. The volume net's logits give `V` (the empty class's softmax) and `S` (the
//! logits, empty class suppressed), which [`project_on_tape`] turns into `Dc, Sc` at both
//! views on the same tape; the label net reads them with the splat's planes, its softmax feeds
//! the depth and color nets, and the loss is the sum of SSCNet's cross-entropy and the three
//! inpainting losses of [`super::inpaint`]. The partial convolutions' validity mask needs
//! `Dc`'s values, so the step reads `Dc` back once. The segmentation net takes no part: the
//! training splats carry the given labels, so no gradient reaches it (it stays as `seg`
//! trained it). The projection's and the color net's grid-sampling backward passes add with
//! float atomics, so joint steps are repeatable only up to the last bits.

use super::data::{class_weights, Target, VIEWS};
use super::inpaint::{depth_loss, label_loss, rgb_loss, weighted, InpaintBatch};
use super::stages::{rng_for, Common, Planes, VolumeStage, IGNORE};
use super::trainer::Stage;
use super::StageKind;
use crate::camera::Camera;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inpaint::{depth_net, label_net};
use crate::nets::inpaint::{InpaintNet, LABEL_INPUTS};
use crate::nets::inpaint_rgb::rgb_net;
use crate::nets::inpaint_rgb::RgbNet;
use crate::nets::inputs::{View, DEPTH_SCALE};
use crate::nets::volume::volume_inputs;
use crate::nets::volume::{VolumeConfig, VolumeNet};
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::nn::module::Module;
use crate::nn::ops;
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use crate::volume::project::project_on_tape;
use crate::volume::Grid;
use anyhow::Result;

/// Views per joint step.
const JOINT_VIEWS: usize = 2;

pub struct JointStage {
    pub c: Common,
    pub volume: VolumeNet,
    pub label: InpaintNet,
    pub depth: InpaintNet,
    pub rgb: RgbNet,
    vol_weights: Vec<f32>,
    label_weights: Vec<f32>,
}

/// One scene's volume pair and views (their splat planes and targets; `Dc, Sc` come from the
/// volume net during the step).
pub struct JointBatch {
    grid: Grid,
    tsdf: Planes,
    evidence: Vec<u8>,
    vol_labels: Planes,
    cams: Vec<Camera>,
    views: Vec<View>,
    targets: Vec<Target>,
}

impl JointStage {
    /// The four nets start from the separately trained weights in `fixed`.
    pub fn new(ctx: &GpuContext, c: Common, fixed: &Weights) -> Result<Self> {
        let size = c.ds.size;
        let volume = VolumeNet::new(ctx, VolumeConfig::new(size), 0)?;
        fixed.load(ctx, NetId::Volume, &volume)?;
        let label = label_net(ctx, size, 0)?;
        fixed.load(ctx, NetId::InpaintLabel, &label)?;
        let depth = depth_net(ctx, size, 0)?;
        fixed.load(ctx, NetId::InpaintDepth, &depth)?;
        let rgb = rgb_net(ctx, size, 0)?;
        fixed.load(ctx, NetId::InpaintRgb, &rgb)?;
        let vol = VolumeStage::new(ctx, c.clone(), 0)?;
        let (_, fill) = c.ds.class_counts()?;
        Ok(JointStage {
            vol_weights: vol.weights().to_vec(),
            label_weights: class_weights(&fill),
            c,
            volume,
            label,
            depth,
            rgb,
        })
    }

    /// `Dc` (K, 1, H, W) and `Sc` (K, C, H, W) of the volume net's output for `cams`, on the
    /// tape, with the logits.
    pub fn guidance(
        &self,
        t: &Tape,
        grid: &Grid,
        tsdf: &Var,
        evidence: &Var,
        cams: &[Camera],
    ) -> Result<(Var, Var, Var)> {
        let ctx = t.ctx();
        let z = self.volume.forward(t, tsdf, evidence)?;
        let coarse = grid.downsampled(4)?;
        let n = coarse.voxels();
        let p = ops::softmax(t, &z, 1)?;
        let v = ops::split_channels(t, &p, &[1, CHANNELS - 1])?.remove(0);
        let mut bias = vec![0f32; CHANNELS];
        bias[0] = -30.0;
        let z3 = ops::reshape(t, &z, &[1, CHANNELS, n])?;
        let s = ops::add(
            t,
            &z3,
            &Var::constant(Tensor::from_slice(ctx, &[1, CHANNELS, 1], &bias)?),
        )?;
        let s = ops::transpose(t, &s)?;
        let far = self.c.ds.far;
        let (dc, sc) = project_on_tape(t, &coarse, CHANNELS, &v, &s, cams, far)?;
        let (k, h, w) = (cams.len(), cams[0].height as usize, cams[0].width as usize);
        let sc = ops::reshape(t, &ops::transpose(t, &sc)?, &[k, CHANNELS, h, w])?;
        Ok((dc, sc, z))
    }
}

impl Stage for JointStage {
    type Batch = JointBatch;

    fn kind(&self) -> StageKind {
        StageKind::Joint
    }

    fn nets(&self) -> Vec<(NetId, &dyn Module)> {
        vec![
            (NetId::Volume, &self.volume),
            (NetId::InpaintLabel, &self.label),
            (NetId::InpaintDepth, &self.depth),
            (NetId::InpaintRgb, &self.rgb),
        ]
    }

    fn batches(&self, seed: u64) -> Box<dyn Fn(u64) -> Result<JointBatch> + Send> {
        let c = self.c.clone();
        Box::new(move |step| {
            let mut rng = rng_for(seed, step, 0);
            let i = c.train[rng.below(c.train.len() as u64) as usize];
            let vs = c.ds.volume_sample(i)?;
            let d = c.ds.volume.input;
            let o = c.ds.volume.output();
            let mut tsdf = Planes::new(&[1, 1, d[0], d[1], d[2]]);
            tsdf.data = vs.tsdf;
            let mut vol_labels = Planes::new(&[1, o[0], o[1], o[2]]);
            vol_labels.data = VolumeStage::sampled_labels(&vs.labels, &mut rng);
            let (mut cams, mut views, mut targets) = (vec![], vec![], vec![]);
            let first = rng.below(VIEWS as u64) as usize;
            for j in 0..JOINT_VIEWS {
                let k = (first + j * VIEWS / JOINT_VIEWS) % VIEWS;
                let s = c.ds.view_sample(i, k, false)?;
                cams.push(s.camera);
                views.push(s.view);
                targets.push(s.gt);
            }
            Ok(JointBatch {
                grid: vs.grid,
                tsdf,
                evidence: vs.evidence,
                vol_labels,
                cams,
                views,
                targets,
            })
        })
    }

    fn loss(&self, t: &Tape, b: &JointBatch) -> Result<(Var, Vec<(&'static str, Var)>)> {
        let ctx = t.ctx();
        let (x, e) = volume_inputs(ctx, &self.volume.config, 1, &b.tsdf.data, &b.evidence)?;
        let (dc, sc, z) = self.guidance(t, &b.grid, &x, &e, &b.cams)?;
        let vw = Tensor::from_slice(ctx, &[CHANNELS], &self.vol_weights)?;
        let vol_ce = ops::cross_entropy(t, &z, &b.vol_labels.tensor(ctx)?, &vw, IGNORE)?;
        // the views' planes with Dc, Sc of this step (the mask needs Dc's values)
        let dcv = dc.read(ctx)?;
        let (h, w) = (b.views[0].height, b.views[0].width);
        let n = h * w;
        let mut planes = InpaintBatch::new(b.views.len(), h, w);
        for (j, (v, gt)) in b.views.iter().zip(&b.targets).enumerate() {
            let mut v = v.clone();
            v.dc = dcv[j * n..(j + 1) * n].to_vec();
            planes.push(&v, gt);
        }
        // the nets' inputs with this step's `Dc, Sc` from the tape in place of the planes'
        // constants: the label input's splat planes (`View::label_pre`, labels, color,
        // depth), the depth input's depth and color and its rule fill (`View::depth_pre`)
        let pre = ops::split_channels(
            t,
            &planes.label_x.var(ctx)?,
            &[CHANNELS + 4, LABEL_INPUTS - CHANNELS - 4],
        )?;
        let dp = ops::split_channels(t, &planes.depth_pre.var(ctx)?, &[4, 1, 1])?;
        let dcs = ops::scaled(t, &dc, DEPTH_SCALE)?;
        let holes = planes.holes.var(ctx)?;
        let mask = planes.mask.var(ctx)?;
        let label_x = ops::cat(t, &[&pre[0], &sc, &dcs, &holes])?;
        let zl = self.label.forward(t, &label_x, &mask)?;
        let l_ce = label_loss(t, &zl, &planes, &self.label_weights)?;
        let s_hat = ops::softmax(t, &zl, 1)?;
        let depth_x = ops::cat(t, &[&dp[0], &dcs, &dp[2], &s_hat, &holes])?;
        let [d_total, ..] = depth_loss(t, &self.depth.forward(t, &depth_x, &mask)?, &planes)?;
        let guide = ops::cat(t, &[&dcs, &s_hat, &holes])?;
        let out = self
            .rgb
            .forward(t, &planes.color.var(ctx)?, &guide, &planes.known.var(ctx)?)?;
        let [c_total, ..] = rgb_loss(t, &out, &planes)?;
        let total = weighted(
            t,
            &[
                (1.0, &vol_ce),
                (1.0, &l_ce),
                (1.0, &d_total),
                (1.0, &c_total),
            ],
        )?;
        Ok((
            total,
            vec![
                ("volume", vol_ce),
                ("label", l_ce),
                ("depth", d_total),
                ("rgb", c_total),
            ],
        ))
    }

    fn validate(&self, ctx: &GpuContext) -> Result<Vec<(String, f64)>> {
        let conf = super::stages::volume_confusion(ctx, &self.volume, &self.c.ds, &self.c.val)?;
        Ok(vec![
            ("volume_miou".into(), conf.mean_iou()),
            (
                "completion_iou".into(),
                super::stages::completion_iou(&conf),
            ),
        ])
    }
}
