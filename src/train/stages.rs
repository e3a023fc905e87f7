//! The stages trained on their own: segmentation and volume completion, and what every
//! stage shares (the sampling of a step's crops, class weights).
//!
//! Sampling: slot `s` of step `k` draws its scene, view, crop and flip from a generator
//! seeded by `(seed, k, s)`, so a batch never depends on what ran before it.

use super::data::{class_weights, fnv, Dataset, Split, Target, VIEWS};
use super::metrics::Confusion;
use super::trainer::Stage;
use super::StageKind;
use crate::formats::png::{DepthImage, RgbImage};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inputs::{self, View};
use crate::nets::seg::{SegConfig, SegNet};
use crate::nets::volume::volume_inputs;
use crate::nets::volume::{VolumeConfig, VolumeNet, NO_POINTS};
use crate::nets::{NetId, Size};
use crate::nn::module::{Forward, Module};
use crate::nn::ops;
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use crate::rng::Rng;
use crate::scene::lighting;
use anyhow::Result;
use std::sync::Arc;

/// Label value the losses skip.
pub const IGNORE: u32 = 255;

/// The generator of slot `slot` of step `step`.
pub fn rng_for(seed: u64, step: u64, slot: u64) -> Rng {
    let mut b = [0u8; 24];
    b[..8].copy_from_slice(&seed.to_le_bytes());
    b[8..16].copy_from_slice(&step.to_le_bytes());
    b[16..].copy_from_slice(&slot.to_le_bytes());
    Rng::new(fnv(&b))
}

/// Crop size of the 2-D nets' training batches at a size.
pub fn crop_size(size: Size) -> (usize, usize) {
    match size {
        Size::Paper => (320, 256),
        _ => (160, 128),
    }
}

/// What every stage holds: the data, its splits, the batch size and crop.
#[derive(Clone)]
pub struct Common {
    pub ds: Arc<Dataset>,
    pub train: Vec<usize>,
    pub val: Vec<usize>,
    pub batch: usize,
    pub crop: (usize, usize),
}

impl Common {
    pub fn new(ds: Dataset, batch: usize) -> Result<Self> {
        let train = ds.split(Split::Train);
        let val = ds.split(Split::Val);
        if train.is_empty() || val.is_empty() {
            anyhow::bail!(
                "{}: {} train and {} validation scenes; at least one of each is needed (build more scenes)",
                ds.root.display(),
                train.len(),
                val.len()
            );
        }
        Ok(Common {
            crop: crop_size(ds.size),
            ds: Arc::new(ds),
            train,
            val,
            batch,
        })
    }

    /// Scene, view, crop rectangle and flip of one slot.
    pub fn pick(&self, rng: &mut Rng) -> (usize, usize, (usize, usize, usize, usize), bool) {
        let i = self.train[rng.below(self.train.len() as u64) as usize];
        let k = rng.below(VIEWS as u64) as usize;
        let (w, h) = self.ds.view;
        let (cw, ch) = self.crop;
        let x0 = rng.below((w - cw + 1) as u64) as usize;
        let y0 = rng.below((h - ch + 1) as u64) as usize;
        let flip = rng.uniform() < 0.5;
        (i, k, (x0, y0, cw, ch), flip)
    }

    /// The validation views: every fifth view of each validation scene.
    pub fn val_views(&self) -> Vec<(usize, usize)> {
        self.val
            .iter()
            .flat_map(|&i| (0..VIEWS).step_by(5).map(move |k| (i, k)))
            .collect()
    }
}

/// Host planes of a batch: data and the shape they go to the GPU in.
pub struct Planes {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Planes {
    pub fn new(shape: &[usize]) -> Self {
        Planes {
            shape: shape.to_vec(),
            data: Vec::with_capacity(shape.iter().product()),
        }
    }

    pub fn tensor(&self, ctx: &GpuContext) -> Result<Tensor> {
        Tensor::from_slice(ctx, &self.shape, &self.data)
    }

    pub fn var(&self, ctx: &GpuContext) -> Result<Var> {
        Ok(Var::constant(self.tensor(ctx)?))
    }
}

/// The seed's depth noise on a clean depth map: Gaussian noise and dropped pixels.
pub fn add_depth_noise(depth: &mut [f32], (sigma, dropout): (f32, f32), rng: &mut Rng) {
    for d in depth.iter_mut().filter(|d| **d > 0.0) {
        if rng.uniform() < dropout {
            *d = 0.0;
        } else {
            *d = (*d + sigma * rng.normal()).max(0.0);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// segmentation

/// The segmentation net on the ground-truth color and noisy depth of the views around `v0`;
/// weighted cross-entropy over pixels with a surface.
pub struct SegStage {
    pub c: Common,
    pub net: SegNet,
    weights: Vec<f32>,
}

pub struct SegBatch {
    x: Planes,
    labels: Planes,
}

impl SegStage {
    pub fn new(ctx: &GpuContext, c: Common, seed: u64) -> Result<Self> {
        let (seg, _) = c.ds.class_counts()?;
        let mut weights = class_weights(&seg);
        weights[0] = 0.0;
        Ok(SegStage {
            net: SegNet::new(ctx, SegConfig::new(c.ds.size), seed)?,
            c,
            weights,
        })
    }

    /// Input planes and labels of one view (noisy depth drawn from `rng`; with `relight` and the
    /// room's extent known, in half the draws its color under other lighting of a strength up
    /// to 1, as
    /// `cssc dataset --lighting` renders it: the renderer's albedo alone left the net unable to
    /// label lit rooms, docs/training.md).
    fn sample(
        ds: &Dataset,
        i: usize,
        k: usize,
        rng: &mut Rng,
        relight: bool,
    ) -> Result<(View, Target)> {
        let s = ds.view_sample(i, k, false)?;
        let mut gt = s.gt;
        let room = ds.scenes[i].room.filter(|_| relight);
        if let Some(room) = room.filter(|_| rng.uniform() < 0.5) {
            let cam = ds.camera(i, k)?;
            let (w, h) = (cam.width, cam.height);
            let mut rgb = RgbImage {
                width: w,
                height: h,
                data: std::mem::take(&mut gt.rgb),
            };
            let depth = DepthImage {
                width: w,
                height: h,
                data: gt.depth.clone(),
            };
            let (strength, seed) = (rng.range(0.2, 1.0), rng.next_u64());
            lighting::relight(&mut rgb, &depth, &cam, room, strength, seed);
            gt.rgb = rgb.data;
        }
        add_depth_noise(&mut gt.depth, ds.scenes[i].noise, rng);
        Ok((s.view, gt))
    }
}

impl Stage for SegStage {
    type Batch = SegBatch;

    fn kind(&self) -> StageKind {
        StageKind::Seg
    }

    fn nets(&self) -> Vec<(NetId, &dyn Module)> {
        vec![(NetId::Seg, &self.net)]
    }

    fn batches(&self, seed: u64) -> Box<dyn Fn(u64) -> Result<SegBatch> + Send> {
        let c = self.c.clone();
        Box::new(move |step| {
            let (cw, ch) = c.crop;
            let mut x = Planes::new(&[c.batch, 4, ch, cw]);
            let mut labels = Planes::new(&[c.batch, ch, cw]);
            for slot in 0..c.batch {
                let mut rng = rng_for(seed, step, slot as u64);
                let (i, k, r, flip) = c.pick(&mut rng);
                let (_, gt) = Self::sample(&c.ds, i, k, &mut rng, true)?;
                let gt = gt.crop(c.ds.view.0, r, flip);
                x.data.extend(inputs::seg_input(&gt.rgb, &gt.depth));
                labels.data.extend(gt.label.iter().map(|&l| l as f32));
            }
            Ok(SegBatch { x, labels })
        })
    }

    fn loss(&self, t: &Tape, b: &SegBatch) -> Result<(Var, Vec<(&'static str, Var)>)> {
        let ctx = t.ctx();
        let z = self.net.forward(t, &b.x.var(ctx)?)?;
        let w = Tensor::from_slice(ctx, &[CHANNELS], &self.weights)?;
        let ce = ops::cross_entropy(t, &z, &b.labels.tensor(ctx)?, &w, 0)?;
        Ok((ce.clone(), vec![("ce", ce)]))
    }

    fn validate(&self, ctx: &GpuContext) -> Result<Vec<(String, f64)>> {
        let conf = seg_confusion(ctx, &self.net, &self.c.ds, &self.c.val_views())?;
        Ok(vec![
            ("miou".into(), conf.mean_iou()),
            ("acc".into(), conf.accuracy()),
        ])
    }
}

/// The confusion of the segmentation net over whole views (noisy depth, fixed draws), pixels
/// with a surface.
pub fn seg_confusion(
    ctx: &GpuContext,
    net: &SegNet,
    ds: &Dataset,
    views: &[(usize, usize)],
) -> Result<Confusion> {
    let mut conf = Confusion::default();
    let (w, h) = ds.view;
    for &(i, k) in views {
        let mut rng = rng_for(0x5E6, i as u64, k as u64);
        let (_, gt) = SegStage::sample(ds, i, k, &mut rng, false)?;
        let x = Var::constant(Tensor::from_slice(
            ctx,
            &[1, 4, h, w],
            &inputs::seg_input(&gt.rgb, &gt.depth),
        )?);
        let z = net.forward(&Tape::inference(ctx), &x)?.read(ctx)?;
        let pred = inputs::argmax_planes(&z, CHANNELS, 1);
        for (&t, &l) in gt.label.iter().zip(&pred).take(w * h) {
            if t != 0 {
                conf.add(t, l);
            }
        }
    }
    Ok(conf)
}

// ---------------------------------------------------------------------------------------------
// volume

/// SSCNet on the cached flipped TSDFs; weighted cross-entropy over the occupied voxels and
/// twice as many empty ones drawn at random each step (SSCNet's sampling), the rest skipped.
pub struct VolumeStage {
    pub c: Common,
    pub net: VolumeNet,
    weights: Vec<f32>,
}

pub struct VolumeBatch {
    tsdf: Planes,
    evidence: Vec<u8>,
    labels: Planes,
}

/// Share of the occupied voxels whose label the volume net's training hides from it (it
/// keeps their occupancy), so that it also learns classes from shape, as it must where the
/// segmentation net labelled the input wrongly.
pub const EVIDENCE_LABEL_DROPOUT: f32 = 0.25;

impl VolumeStage {
    pub fn new(ctx: &GpuContext, c: Common, seed: u64) -> Result<Self> {
        let mut counts = [0u64; CHANNELS];
        for &i in &c.train {
            for &l in &c.ds.volume_sample(i)?.labels {
                counts[(l as usize).min(CHANNELS - 1)] += 1;
            }
        }
        // the sampled empty voxels: twice the occupied ones
        counts[0] = 2 * counts[1..].iter().sum::<u64>();
        Ok(VolumeStage {
            net: VolumeNet::new(ctx, VolumeConfig::new(c.ds.size), seed)?,
            weights: class_weights(&counts),
            c,
        })
    }

    /// The class weights of the loss.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// SSCNet's sampling: occupied voxels keep their label; of the empty ones, about twice
    /// as many as occupied keep 0; the others are skipped.
    pub fn sampled_labels(labels: &[u8], rng: &mut Rng) -> Vec<f32> {
        let occupied = labels.iter().filter(|&&l| l != 0).count();
        let empty = labels.len() - occupied;
        let keep = if empty == 0 {
            0.0
        } else {
            (2.0 * occupied as f32 / empty as f32).min(1.0)
        };
        labels
            .iter()
            .map(|&l| {
                if l != 0 {
                    l as f32
                } else if rng.uniform() < keep {
                    0.0
                } else {
                    IGNORE as f32
                }
            })
            .collect()
    }
}

impl Stage for VolumeStage {
    type Batch = VolumeBatch;

    fn kind(&self) -> StageKind {
        StageKind::Volume
    }

    fn nets(&self) -> Vec<(NetId, &dyn Module)> {
        vec![(NetId::Volume, &self.net)]
    }

    fn batches(&self, seed: u64) -> Box<dyn Fn(u64) -> Result<VolumeBatch> + Send> {
        let c = self.c.clone();
        Box::new(move |step| {
            let d = c.ds.volume.input;
            let o = c.ds.volume.output();
            let mut tsdf = Planes::new(&[c.batch, 1, d[0], d[1], d[2]]);
            let mut labels = Planes::new(&[c.batch, o[0], o[1], o[2]]);
            let mut evidence = Vec::new();
            for slot in 0..c.batch {
                let mut rng = rng_for(seed, step, slot as u64);
                let i = c.train[rng.below(c.train.len() as u64) as usize];
                let v = c.ds.volume_sample(i)?;
                tsdf.data.extend(v.tsdf);
                labels
                    .data
                    .extend(Self::sampled_labels(&v.labels, &mut rng));
                evidence.extend(v.evidence.iter().map(|&e| {
                    if e != NO_POINTS && rng.uniform() < EVIDENCE_LABEL_DROPOUT {
                        0
                    } else {
                        e
                    }
                }));
            }
            Ok(VolumeBatch {
                tsdf,
                evidence,
                labels,
            })
        })
    }

    fn loss(&self, t: &Tape, b: &VolumeBatch) -> Result<(Var, Vec<(&'static str, Var)>)> {
        let ctx = t.ctx();
        let (x, e) = volume_inputs(
            ctx,
            &self.net.config,
            b.tsdf.shape[0],
            &b.tsdf.data,
            &b.evidence,
        )?;
        let z = self.net.forward(t, &x, &e)?;
        let w = Tensor::from_slice(ctx, &[CHANNELS], &self.weights)?;
        let ce = ops::cross_entropy(t, &z, &b.labels.tensor(ctx)?, &w, IGNORE)?;
        Ok((ce.clone(), vec![("ce", ce)]))
    }

    fn validate(&self, ctx: &GpuContext) -> Result<Vec<(String, f64)>> {
        let conf = volume_confusion(ctx, &self.net, &self.c.ds, &self.c.val)?;
        Ok(vec![
            ("miou".into(), conf.mean_iou()),
            ("completion_iou".into(), completion_iou(&conf)),
        ])
    }
}

/// Voxel confusion of the volume net (arg-max class) against SSCNet's ground truth.
pub fn volume_confusion(
    ctx: &GpuContext,
    net: &VolumeNet,
    ds: &Dataset,
    scenes: &[usize],
) -> Result<Confusion> {
    Ok(confusion_shifted(&scene_logits(ctx, net, ds, scenes)?, 0.0))
}

/// SSCNet's ground truth and the volume net's logits of each scene.
fn scene_logits(
    ctx: &GpuContext,
    net: &VolumeNet,
    ds: &Dataset,
    scenes: &[usize],
) -> Result<Vec<(Vec<u8>, Vec<f32>)>> {
    scenes
        .iter()
        .map(|&i| {
            let v = ds.volume_sample(i)?;
            let (x, e) = volume_inputs(ctx, &net.config, 1, &v.tsdf, &v.evidence)?;
            let z = net.forward(&Tape::inference(ctx), &x, &e)?.read(ctx)?;
            Ok((v.labels, z))
        })
        .collect()
}

/// The confusion of arg-max classes ([`inputs::argmax_planes`]) with `shift` added to the
/// empty logit.
fn confusion_shifted(samples: &[(Vec<u8>, Vec<f32>)], shift: f32) -> Confusion {
    let mut conf = Confusion::default();
    for (labels, z) in samples {
        let mut z = z.clone();
        z[..labels.len()].iter_mut().for_each(|v| *v += shift);
        for (t, p) in labels.iter().zip(inputs::argmax_planes(&z, CHANNELS, 0)) {
            conf.add(*t, p);
        }
    }
    conf
}

/// The calibration of the empty class (see [`calibrate_empty`]).
#[derive(Clone, Copy, Debug)]
pub struct Calibration {
    /// Added to the empty logit.
    pub shift: f32,
    /// Mean IoU before and after.
    pub miou: (f64, f64),
}

/// The shift of the volume net's empty logit (a multiple of 0.25 in -4..8) that gives the
/// best mean voxel IoU on `scenes` (the validation split). SSCNet's loss sees about twice as
/// many empty voxels as occupied ones of the many more there are, so the trained net calls too
/// much space occupied; one scalar per net corrects that, as the validation split measures it.
pub fn calibrate_empty(
    ctx: &GpuContext,
    net: &VolumeNet,
    ds: &Dataset,
    scenes: &[usize],
) -> Result<Calibration> {
    let samples = scene_logits(ctx, net, ds, scenes)?;
    let miou = |shift: f32| confusion_shifted(&samples, shift).mean_iou();
    let before = miou(0.0);
    let (mut shift, mut after) = (0.0, before);
    for k in -16..=32 {
        let s = k as f32 * 0.25;
        let m = miou(s);
        if m > after {
            (shift, after) = (s, m);
        }
    }
    Ok(Calibration {
        shift,
        miou: (before, after),
    })
}

/// Occupied-against-empty IoU of a confusion matrix.
pub fn completion_iou(c: &Confusion) -> f64 {
    let (mut tp, mut fp, mut fneg) = (0u64, 0u64, 0u64);
    for t in 0..CHANNELS {
        for p in 0..CHANNELS {
            match (t != 0, p != 0) {
                (true, true) => tp += c.m[t][p],
                (false, true) => fp += c.m[t][p],
                (true, false) => fneg += c.m[t][p],
                _ => {}
            }
        }
    }
    tp as f64 / (tp + fp + fneg).max(1) as f64
}
