//! The volume completion network (SSCNet, Song et al. 2017): the flipped TSDF of the input
//! depth in, 12-class logits (0 = empty) at a quarter of its resolution out.
//!
//! The seed maps "P's volumetric occupancy grid V" to `Vc`, and `P0` carries labels (from the
//! label image or the segmentation net), so besides SSCNet's TSDF the net sees that labelled
//! occupancy as [`EVIDENCE`] planes at its output resolution (see [`evidence_planes`]),
//! joined to the features after the pooling (as two-stream SSC nets join 2-D semantics,
//! Garbade et al. 2019), and added to the logits as a fixed prior ([`EVIDENCE_PRIOR`]).
//! Without them a depth-only net has to guess every class from shape.
//!
//! SSCNet's layer list: a 7x7x7 stride-2 convolution; a residual block to the second width
//! (1x1x1 projection on the skip); 2x2x2 max pooling; two residual blocks at the third width;
//! two residual blocks of dilation-2 3x3x3 convolutions; the outputs of the last three blocks
//! concatenated; two 1x1x1 convolutions and the 1x1x1 classifier. ReLU after every
//! convolution, no batch norm (as in SSCNet). Tensors are (N, C, X, Y, Z).

use super::Size;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{Conv, ConvBlock};
use crate::nn::module::{Forward, Init, Item, Module};
use crate::nn::ops::{activation, add, cat, max_pool, mul, Window};
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use anyhow::{bail, Result};

/// Planes of the labelled-occupancy input: plane 0 = the voxel holds points of `P0`, plane
/// `c` (1..) = they are labelled `c`.
pub const EVIDENCE: usize = CHANNELS;

/// The logit the evidence adds, before the net's own: `EVIDENCE_PRIOR` to class `c` where
/// the voxel holds points labelled `c`, to the empty class where it holds none. The net so
/// starts from the observed volume and learns what to change (what the input cannot see, and
/// labels the segmentation got wrong).
pub const EVIDENCE_PRIOR: f32 = 4.0;

/// The code of a voxel without points in [`evidence_codes`].
pub const NO_POINTS: u8 = 255;

/// One code per voxel of a voxelization of `P0` (occupancy and majority label per voxel) on
/// the net's output grid: [`NO_POINTS`], or the points' label (0 = unlabelled).
pub fn evidence_codes(occupancy: &[f32], labels: &[f32]) -> Vec<u8> {
    occupancy
        .iter()
        .zip(labels)
        .map(|(&o, &l)| {
            if o > 0.0 {
                (l as usize).min(EVIDENCE - 1) as u8
            } else {
                NO_POINTS
            }
        })
        .collect()
}

/// The evidence planes (C, X, Y, Z) of [`evidence_codes`].
pub fn evidence_planes(codes: &[u8]) -> Vec<f32> {
    let n = codes.len();
    let mut e = vec![0.0; EVIDENCE * n];
    for (i, &c) in codes.iter().enumerate() {
        if c != NO_POINTS {
            e[i] = 1.0;
            if c > 0 {
                e[c as usize * n + i] = 1.0;
            }
        }
    }
    e
}

/// Sizes of the volume network.
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeConfig {
    /// Input grid (X, Y, Z), multiples of 4; the output is a quarter of it.
    pub input: [usize; 3],
    /// Channels after the first convolution, of the full-resolution and the pooled blocks.
    pub widths: [usize; 3],
    /// Channels of the 1x1x1 head.
    pub head: usize,
}

impl VolumeConfig {
    pub fn new(size: Size) -> Self {
        match size {
            Size::Toy => VolumeConfig {
                input: [16, 8, 16],
                widths: [4, 6, 8],
                head: 8,
            },
            // 120x72x120 at 4 cm (SSCNet's box at half resolution): 30x18x30 out at 16 cm
            Size::Tiny => VolumeConfig {
                input: [120, 72, 120],
                widths: [8, 12, 16],
                head: 32,
            },
            Size::Paper => VolumeConfig {
                input: [240, 144, 240],
                widths: [16, 32, 64],
                head: 128,
            },
        }
    }

    /// The output grid (X, Y, Z).
    pub fn output(&self) -> [usize; 3] {
        self.input.map(|d| d / 4)
    }
}

/// `relu(conv(relu(conv(x))) + skip(x))`, the skip a 1x1x1 projection where widths differ.
struct Residual {
    a: ConvBlock,
    b: Conv,
    skip: Option<Conv>,
}

impl Residual {
    fn new(init: &Init, cin: usize, cout: usize, dilation: usize) -> Result<Self> {
        let c3 = |i, o| ConvSpec::conv3d(i, o, 3, 1, dilation, dilation);
        Ok(Residual {
            a: ConvBlock::new(&init.sub("a"), c3(cin, cout), false, Some(Activation::Relu))?,
            b: Conv::new(&init.sub("b"), c3(cout, cout), true)?,
            skip: (cin != cout)
                .then(|| {
                    Conv::new(
                        &init.sub("skip"),
                        ConvSpec::conv3d(cin, cout, 1, 1, 0, 1),
                        true,
                    )
                })
                .transpose()?,
        })
    }
}

impl Module for Residual {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        self.a.visit(f);
        self.b.visit(f);
        if let Some(s) = &self.skip {
            s.visit(f);
        }
    }
}

impl Forward for Residual {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let h = self.b.forward(t, &self.a.forward(t, x)?)?;
        let s = match &self.skip {
            Some(s) => s.forward(t, x)?,
            None => x.clone(),
        };
        activation(t, Activation::Relu, &add(t, &h, &s)?)
    }
}

pub struct VolumeNet {
    pub config: VolumeConfig,
    conv1: ConvBlock,
    res1: Residual,
    res2: Residual,
    res3: Residual,
    dil1: Residual,
    dil2: Residual,
    head: [ConvBlock; 2],
    classify: Conv,
}

impl VolumeNet {
    pub fn new(ctx: &GpuContext, config: VolumeConfig, seed: u64) -> Result<Self> {
        let init = Init::new(ctx, seed);
        let [c1, c2, c3] = config.widths;
        let one = |i, o| ConvSpec::conv3d(i, o, 1, 1, 0, 1);
        let relu = Some(Activation::Relu);
        Ok(VolumeNet {
            conv1: ConvBlock::new(
                &init.sub("conv1"),
                ConvSpec::conv3d(1, c1, 7, 2, 3, 1),
                false,
                relu,
            )?,
            res1: Residual::new(&init.sub("res1"), c1, c2, 1)?,
            res2: Residual::new(&init.sub("res2"), c2 + EVIDENCE, c3, 1)?,
            res3: Residual::new(&init.sub("res3"), c3, c3, 1)?,
            dil1: Residual::new(&init.sub("dil1"), c3, c3, 2)?,
            dil2: Residual::new(&init.sub("dil2"), c3, c3, 2)?,
            head: [
                ConvBlock::new(&init.sub("head.0"), one(3 * c3, config.head), false, relu)?,
                ConvBlock::new(
                    &init.sub("head.1"),
                    one(config.head, config.head),
                    false,
                    relu,
                )?,
            ],
            classify: Conv::new(&init.sub("classify"), one(config.head, CHANNELS), true)?,
            config,
        })
    }
}

impl Module for VolumeNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        self.conv1.visit(f);
        for r in [&self.res1, &self.res2, &self.res3, &self.dil1, &self.dil2] {
            r.visit(f);
        }
        for h in &self.head {
            h.visit(f);
        }
        self.classify.visit(f);
    }
}

impl VolumeNet {
    /// Add `shift` to the empty class's logit (the classifier's bias of class 0).
    pub fn shift_empty_logit(&self, ctx: &GpuContext, shift: f32) -> Result<()> {
        let b = self.classify.b.as_ref().expect("the classifier has a bias");
        let mut v = b.value.read(ctx)?;
        v[0] += shift;
        b.value.write(ctx, &v)
    }

    /// (N, 1, X, Y, Z) flipped TSDF and (N, [`EVIDENCE`], X/4, Y/4, Z/4) labelled occupancy
    /// to (N, 12, X/4, Y/4, Z/4) logits.
    pub fn forward(&self, t: &Tape, x: &Var, evidence: &Var) -> Result<Var> {
        let d = &self.config.input;
        if x.shape.len() != 5 || x.shape[1] != 1 || x.shape[2..] != d[..] {
            bail!(
                "the volume net takes (N, 1, {}, {}, {}), got {:?}",
                d[0],
                d[1],
                d[2],
                x.shape
            );
        }
        let o = self.config.output();
        if evidence.shape.len() != 5
            || evidence.shape[0] != x.shape[0]
            || evidence.shape[1] != EVIDENCE
            || evidence.shape[2..] != o[..]
        {
            bail!(
                "the volume net's evidence is (N, {EVIDENCE}, {}, {}, {}), got {:?}",
                o[0],
                o[1],
                o[2],
                evidence.shape
            );
        }
        let h = self.res1.forward(t, &self.conv1.forward(t, x)?)?;
        let h = max_pool(t, &h, &Window::cube(2, 2, 0))?;
        let h = cat(t, &[&h, evidence])?;
        let a = self.res3.forward(t, &self.res2.forward(t, &h)?)?;
        let b = self.dil1.forward(t, &a)?;
        let c = self.dil2.forward(t, &b)?;
        let mut h = cat(t, &[&a, &b, &c])?;
        for l in &self.head {
            h = l.forward(t, &h)?;
        }
        let z = self.classify.forward(t, &h)?;
        // the prior: evidence * w + b per class (module docs)
        let ctx = t.ctx();
        let k = EVIDENCE_PRIOR;
        let per_class = |v: Vec<f32>| -> Result<Var> {
            Ok(Var::constant(Tensor::from_slice(
                ctx,
                &[1, EVIDENCE, 1, 1, 1],
                &v,
            )?))
        };
        let mut w = vec![k; EVIDENCE];
        w[0] = -k;
        let mut b = vec![0.0; EVIDENCE];
        b[0] = k;
        let prior = add(t, &mul(t, evidence, &per_class(w)?)?, &per_class(b)?)?;
        add(t, &z, &prior)
    }
}

/// The volume net's two inputs for a batch of `n`: flipped TSDFs and evidence codes, one
/// scene after the other.
pub fn volume_inputs(
    ctx: &GpuContext,
    c: &VolumeConfig,
    n: usize,
    tsdf: &[f32],
    evidence: &[u8],
) -> Result<(Var, Var)> {
    let [x, y, z] = c.input;
    let [a, b, d] = c.output();
    let planes: Vec<f32> = evidence
        .chunks(a * b * d)
        .flat_map(evidence_planes)
        .collect();
    Ok((
        Var::constant(Tensor::from_slice(ctx, &[n, 1, x, y, z], tsdf)?),
        Var::constant(Tensor::from_slice(ctx, &[n, EVIDENCE, a, b, d], &planes)?),
    ))
}
