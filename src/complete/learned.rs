//! The learned stages: the segmentation net, SSCNet volume completion and the three
//! inpainting nets behind the same traits as the non-learned stages, with weights from
//! `weights/<size>/<net>.safetensors` (SPEC.md).
//!
//! How it works: each stage reads its maps back to the host (a step view is 320x240 at `tiny`,
//! so this costs a few milliseconds), turns them into the net's channels with
//! [`crate::nets::inputs`] (the functions training uses), runs the net on an inference tape
//! and uploads the result in the layout the scheduler expects. The volume net sees the flipped
//! TSDF on SSCNet's box in front of the camera (4.8 x 2.88 x 4.8 m) and gives `Vc` at a
//! quarter of its resolution; `V` is the softmax's empty probability, `S` the logits with the
//! empty class suppressed, so that `Sc` is the distribution over the classes of surfaces.
//! Where the pipeline's grid is finer than that output (`tiny`: 5 cm against 16 cm), the net
//! labels the observed volume on the fine grid instead ([`super::fuse`]).
//! The label and depth nets add their priors ([`crate::nets::inpaint::Prior`]): `Sc`'s class
//! to the label logits, `Dc` (and the known depth, and the rule's multi-scale fill at holes
//! `Vc` does not guide) to the depth, so each starts from the volume-guided fill and learns
//! what to change. Only holes where `Vc` shows a surface are filled, and only where the label
//! net gives empty at most [`FILL_EMPTY_MAX`]; the depth net may move their `Dc` by at most
//! [`GUIDED_REFINE`] voxels. The label net's probabilities are kept between the label, depth
//! and color calls of a step.

use super::stages::{Filled, GivenLabels, Inpainter, Segmenter, Stages, StepView, VolumeCompleter};
use crate::camera::Camera;
use crate::cloud::{pack_attr, unpack_attr, PointCloud};
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inpaint::{InpaintConfig, InpaintNet, Prior, DEPTH_INPUTS, LABEL_INPUTS};
use crate::nets::inpaint_rgb::{RgbConfig, RgbNet, RGB_GUIDE};
use crate::nets::inputs::{self, View, DEPTH_SCALE};
use crate::nets::seg::{SegConfig, SegNet};
use crate::nets::volume::{evidence_codes, evidence_planes, VolumeConfig, VolumeNet, EVIDENCE};
use crate::nets::Size;
use crate::nn::checkpoint;
use crate::nn::module::{Forward, Module};
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use crate::volume::project::GpuVolume;
use crate::volume::{tsdf, voxelize, Grid};
use anyhow::{bail, Context, Result};
use std::cell::RefCell;
use std::path::{Path, PathBuf};

/// SSCNet's box edge along x and z (m).
pub const SSCNET_EXTENT: f32 = 4.8;
/// Added to `Dc` at guided holes, in voxels of `Vc` (as [`super::stages::GuidedInpaint`]'s
/// default: a ray enters a surface voxel before it reaches the surface inside it).
const GUIDED_DEPTH_OFFSET: f32 = 0.5;
/// How far (in voxels of `Vc`) the depth net may move a guided hole's depth from `Dc` plus
/// [`GUIDED_DEPTH_OFFSET`]. Chosen on the validation rooms (C_0.02 with given labels, limits
/// 0 / 0.15 / 0.25 / 0.35 / 0.5: 80.04 / 80.14 / 80.19 / 80.17 / 80.04).
const GUIDED_REFINE: f32 = 0.25;
/// The label net's empty probability above which a guided hole stays open (validation rooms,
/// README: 0.5, i.e. "empty is the best class", lost C_0.02 to the rule; 0.9 lost label IoU).
const FILL_EMPTY_MAX: f32 = 0.7;
/// The logit given to the empty class in `S` (suppressed).
const EMPTY_LOGIT: f32 = -30.0;

/// The nets of the learned stages, by file name under a weights folder.
pub const NETS: [&str; 5] = [
    SegNet::NAME,
    VolumeNet::NAME,
    "inpaint_label",
    "inpaint_depth",
    RgbNet::NAME,
];

/// The weights folder of a size: `<dir>/<net>.safetensors`.
#[derive(Clone, Debug)]
pub struct Weights {
    pub dir: PathBuf,
    pub size: Size,
}

impl Weights {
    /// The shipped weights of `size`: `<root>/<size>` of the first weights root that has that
    /// folder among [`Weights::roots`] (the source tree's `weights` last); the source tree's
    /// when none has.
    pub fn shipped(size: Size) -> Self {
        Weights::first_of(&Weights::roots(), size)
    }

    /// `<root>/<size>` of the first of `roots` that has it, else of the last root.
    fn first_of(roots: &[PathBuf], size: Size) -> Self {
        let dir = roots
            .iter()
            .map(|r| r.join(size.name()))
            .find(|d| d.is_dir())
            .or_else(|| roots.last().map(|r| r.join(size.name())))
            .unwrap_or_default();
        Weights { dir, size }
    }

    /// Where shipped weights are looked for, in order: `$CSSC_WEIGHTS` (a folder holding
    /// `tiny/`, `paper/`), `weights/` beside the executable and `../share/cssc/weights` from it
    /// (an installed or copied binary), then `weights/` of the source tree it was built from.
    pub fn roots() -> Vec<PathBuf> {
        let mut roots = Vec::new();
        if let Some(d) = std::env::var_os("CSSC_WEIGHTS") {
            roots.push(PathBuf::from(d));
        }
        if let Some(bin) = std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf))
        {
            roots.push(bin.join("weights"));
            roots.push(bin.join("../share/cssc/weights"));
        }
        roots.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("weights"));
        roots
    }

    /// The weights in `dir`, or the shipped ones.
    pub fn in_dir_or_shipped(dir: Option<&Path>, size: Size) -> Self {
        match dir {
            Some(d) => Weights {
                dir: d.to_path_buf(),
                size,
            },
            None => Weights::shipped(size),
        }
    }

    pub fn path(&self, net: &str) -> PathBuf {
        self.dir.join(format!("{net}.safetensors"))
    }

    /// The nets whose file is missing.
    pub fn missing(&self) -> Vec<&'static str> {
        NETS.iter()
            .copied()
            .filter(|n| !self.path(n).is_file())
            .collect()
    }

    /// Load `net` (built at this size) from its file, in eval mode.
    pub fn load(&self, ctx: &GpuContext, name: &'static str, net: &dyn Module) -> Result<()> {
        let p = self.path(name);
        if !p.is_file() {
            bail!(
                "{}: no weights for {name} (train them with `cssc train`, or use --stages classical)",
                p.display()
            );
        }
        checkpoint::load(ctx, &p, net, &self.size.meta(name), None)
            .with_context(|| format!("loading {name}"))?;
        net.set_training(false);
        Ok(())
    }
}

/// The label net at a size.
pub fn label_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<InpaintNet> {
    let c = InpaintConfig::new(size, LABEL_INPUTS, CHANNELS).with_prior(Prior::Labels {
        sc: CHANNELS + 4, // after the splat's labels, color and depth
    });
    InpaintNet::new(ctx, c, seed)
}

/// The depth net at a size.
pub fn depth_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<InpaintNet> {
    // depth, color (3), Dc, the rule's fill, label probabilities, holes
    let c = InpaintConfig::new(size, DEPTH_INPUTS, 1).with_prior(Prior::Depth {
        depth: 0,
        dc: 4,
        fill: 5,
        holes: DEPTH_INPUTS - 1,
    });
    let net = InpaintNet::new(ctx, c, seed)?;
    // the last level starts at zero, so that a fresh net gives its prior (the rule's depth)
    // and learns the residual from there
    for p in net.params() {
        if p.name.starts_with("dec.0.") {
            p.value.write(ctx, &vec![0.0; p.value.numel()])?;
        }
    }
    Ok(net)
}

/// The color net at a size.
pub fn rgb_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<RgbNet> {
    RgbNet::new(ctx, RgbConfig::new(size, RGB_GUIDE), seed)
}

/// One image's planes as a (1, C, H, W) constant.
pub fn image(ctx: &GpuContext, data: &[f32], h: usize, w: usize) -> Result<Var> {
    let c = data.len() / (h * w);
    Ok(Var::constant(Tensor::from_slice(ctx, &[1, c, h, w], data)?))
}

/// Which stages a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Choice {
    Learned,
    Classical,
}

impl Choice {
    pub fn by_name(s: &str) -> Result<Self> {
        match s {
            "learned" => Ok(Choice::Learned),
            "classical" => Ok(Choice::Classical),
            _ => bail!("unknown --stages {s:?}: use learned or classical"),
        }
    }

    /// The name `by_name` reads.
    pub fn name(self) -> &'static str {
        match self {
            Choice::Learned => "learned",
            Choice::Classical => "classical",
        }
    }

    /// `choice`, or by default learned where no weights file is `missing`
    /// ([`Weights::missing`]), else classical.
    pub fn resolve(choice: Option<Choice>, missing: &[&str]) -> Choice {
        choice.unwrap_or(if missing.is_empty() {
            Choice::Learned
        } else {
            Choice::Classical
        })
    }
}

/// The stages of a run: `choice` (default: learned where every weights file is there, else
/// classical). Without a label image the segmentation net labels the input (it has no
/// classical counterpart, so the classical stages use it too when its weights exist).
pub fn stages(
    ctx: &GpuContext,
    choice: Option<Choice>,
    w: &Weights,
    labels: Option<LabelImage>,
) -> Result<Stages> {
    let missing = w.missing();
    let choice = Choice::resolve(choice, &missing);
    let from = Some(w.dir.display().to_string());
    let segmenter = |labels: Option<LabelImage>| -> Result<Box<dyn Segmenter>> {
        Ok(match labels {
            Some(l) => Box::new(GivenLabels(Some(l))),
            None if w.path(SegNet::NAME).is_file() => Box::new(LearnedSeg::load(ctx, w)?),
            None => Box::new(GivenLabels(None)),
        })
    };
    match choice {
        Choice::Classical => {
            let mut s = Stages::classical(None);
            s.segmenter = segmenter(labels)?;
            if labels_used_net(&s) {
                s.weights = from;
            }
            Ok(s)
        }
        Choice::Learned => {
            if !missing.is_empty() {
                bail!(
                    "{}: no weights for {} (train them with `cssc train`, or use --stages classical)",
                    w.dir.display(),
                    missing.join(", ")
                );
            }
            Ok(Stages {
                segmenter: segmenter(labels)?,
                volume: Box::new(LearnedVolume::load(ctx, w)?),
                inpainter: Box::new(LearnedInpaint::load(ctx, w)?),
                weights: from,
            })
        }
    }
}

fn labels_used_net(s: &Stages) -> bool {
    s.segmenter.name().starts_with("segmentation net")
}

// ---------------------------------------------------------------------------------------------
// segmentation

/// Segmentation by the net, at its resolution (the input is sampled down to it and the labels
/// up again, nearest); pixels are labelled with the best non-empty class.
pub struct LearnedSeg {
    pub net: SegNet,
}

impl LearnedSeg {
    pub fn load(ctx: &GpuContext, w: &Weights) -> Result<Self> {
        let net = SegNet::new(ctx, SegConfig::new(w.size), 0)?;
        w.load(ctx, SegNet::NAME, &net)?;
        Ok(LearnedSeg { net })
    }

    /// Class probabilities (C planes) at the net's resolution of an RGB-D image sampled down
    /// (nearest) to it.
    pub fn probabilities(
        &self,
        ctx: &GpuContext,
        rgb: &RgbImage,
        depth: &DepthImage,
    ) -> Result<(Vec<f32>, usize, usize)> {
        let (nw, nh) = self.net.config.resolution;
        let (w, h) = (rgb.width as usize, rgb.height as usize);
        let at = |i: usize| ((i / nw) * h / nh) * w + (i % nw) * w / nw;
        let px: Vec<[u8; 3]> = (0..nw * nh).map(|i| rgb.data[at(i)]).collect();
        let d: Vec<f32> = (0..nw * nh).map(|i| depth.data[at(i)]).collect();
        let x = image(ctx, &inputs::seg_input(&px, &d), nh, nw)?;
        let z = self.net.forward(&Tape::inference(ctx), &x)?.read(ctx)?;
        Ok((inputs::softmax_planes(&z, CHANNELS), nw, nh))
    }
}

/// The least share of the image a class must win to stay in the segmentation (else its
/// pixels take their best remaining class), chosen on validation rooms (README).
pub const MIN_CLASS_SHARE: f64 = 0.03;

/// Per pixel the best non-empty class of `p` (C planes) among the classes that win at least
/// `share` of the pixels. A class the net calls on a few stray pixels is mostly one the
/// scene lacks, and in the mean IoU such a class counts as a zero.
pub fn common_classes(p: &[f32], share: f64) -> Vec<u8> {
    let n = p.len() / CHANNELS;
    let lab = inputs::argmax_planes(p, CHANNELS, 1);
    let mut count = [0usize; CHANNELS];
    for &l in &lab {
        count[l as usize] += 1;
    }
    let keep: Vec<bool> = (0..CHANNELS)
        .map(|c| c > 0 && count[c] as f64 >= share * n as f64)
        .collect();
    if !keep.iter().any(|&k| k) {
        return lab;
    }
    // a pixel whose best class is kept keeps it (the same arg-max, restricted)
    inputs::argmax_planes_among(p, &keep)
}

impl Segmenter for LearnedSeg {
    fn name(&self) -> String {
        format!(
            "segmentation net ({}x{})",
            self.net.config.resolution.0, self.net.config.resolution.1
        )
    }

    fn segment(&self, rgb: &RgbImage, depth: &DepthImage) -> Result<LabelImage> {
        let ctx = GpuContext::shared()?;
        if (rgb.width, rgb.height) != (depth.width, depth.height) {
            bail!(
                "RGB is {}x{} but depth is {}x{}",
                rgb.width,
                rgb.height,
                depth.width,
                depth.height
            );
        }
        let (p, nw, nh) = self.probabilities(ctx, rgb, depth)?;
        let lab = common_classes(&p, MIN_CLASS_SHARE);
        let (w, h) = (rgb.width as usize, rgb.height as usize);
        let data = (0..w * h)
            .map(|i| lab[((i / w) * nh / h) * nw + (i % w) * nw / w])
            .collect();
        Ok(LabelImage {
            width: rgb.width,
            height: rgb.height,
            data,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// volume

/// SSCNet volume completion by the net.
pub struct LearnedVolume {
    pub net: VolumeNet,
}

impl LearnedVolume {
    pub fn load(ctx: &GpuContext, w: &Weights) -> Result<Self> {
        let net = VolumeNet::new(ctx, VolumeConfig::new(w.size), 0)?;
        w.load(ctx, VolumeNet::NAME, &net)?;
        Ok(LearnedVolume { net })
    }

    /// The input grid for `cam` (SSCNet's box at the net's input resolution, floor of `p0`
    /// at its bottom) and the flipped TSDF of `depth` on it.
    pub fn input(
        config: &VolumeConfig,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
    ) -> Result<(Grid, Vec<f32>)> {
        let floor = tsdf::floor_height(p0).context("the input cloud is empty")?;
        let voxel = SSCNET_EXTENT / config.input[0] as f32;
        let dims = config.input.map(|d| d as u32);
        let grid = tsdf::sscnet_grid(cam, floor, dims, voxel);
        let margin = (tsdf::MARGIN as f32 * 0.02 / voxel).round().max(1.0) as u32;
        let t = tsdf::encode(ctx, depth, cam, &grid, margin)?;
        Ok((grid, t))
    }

    /// The net's evidence codes ([`crate::nets::volume::evidence_codes`]) of `p0` on the
    /// output grid of `grid` (the input grid of [`Self::input`]).
    pub fn evidence(ctx: &GpuContext, p0: &PointCloud, grid: &Grid) -> Result<Vec<u8>> {
        let v = voxelize::voxelize(ctx, p0, &grid.downsampled(4)?)?;
        Ok(evidence_codes(&v.occupancy, &v.labels))
    }

    /// SSCNet's ground truth on the output grid of `grid`: the labels of `gt` voxelized at
    /// the input resolution, blocks of 4^3 by SSCNet's rule.
    pub fn ground_truth(ctx: &GpuContext, gt: &PointCloud, grid: &Grid) -> Result<Vec<u8>> {
        let fine = voxelize::voxelize(ctx, gt, grid)?;
        let coarse = voxelize::downsample_labels(ctx, &fine.labels, grid, 4)?;
        Ok(coarse.iter().map(|&l| l as u8).collect())
    }

    /// Logits (C, X/4, Y/4, Z/4) of a flipped TSDF and the evidence codes of `P0`.
    pub fn logits(&self, ctx: &GpuContext, tsdf: &[f32], evidence: &[u8]) -> Result<Vec<f32>> {
        let (x, e) = volume_inputs(ctx, &self.net.config, 1, tsdf, evidence)?;
        self.net.forward(&Tape::inference(ctx), &x, &e)?.read(ctx)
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

/// `Vc` on the GPU from the volume net's logits (C, X, Y, Z) on `grid` (module docs).
pub fn volume_from_logits(ctx: &GpuContext, grid: &Grid, logits: &[f32]) -> Result<GpuVolume> {
    let n = grid.voxels();
    if logits.len() != n * CHANNELS {
        bail!(
            "{} logits for grid {:?} of {CHANNELS} classes",
            logits.len(),
            grid.dims
        );
    }
    let mut v = vec![0f32; n];
    let mut s = vec![0f32; n * CHANNELS];
    for i in 0..n {
        let m = (0..CHANNELS)
            .map(|c| logits[c * n + i])
            .fold(f32::MIN, f32::max);
        let sum: f32 = (0..CHANNELS).map(|c| (logits[c * n + i] - m).exp()).sum();
        v[i] = (logits[i] - m).exp() / sum;
        for c in 0..CHANNELS {
            s[i * CHANNELS + c] = if c == 0 {
                EMPTY_LOGIT
            } else {
                logits[c * n + i]
            };
        }
    }
    GpuVolume::from_buffers(ctx, grid, CHANNELS, ctx.upload(&v), ctx.upload(&s))
}

impl VolumeCompleter for LearnedVolume {
    fn name(&self) -> String {
        let d = self.net.config.output();
        format!("SSCNet volume net ({}x{}x{} out)", d[0], d[1], d[2])
    }

    fn complete(
        &self,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
    ) -> Result<GpuVolume> {
        let (input, t) = Self::input(&self.net.config, ctx, p0, depth, cam)?;
        let e = Self::evidence(ctx, p0, &input)?;
        let z = self.logits(ctx, &t, &e)?;
        let out = input.downsampled(4)?;
        // a pipeline grid finer than the net's output: the net labels the observed volume
        if grid.voxel_size < out.voxel_size * 0.99 {
            super::fuse::fuse(ctx, &out, &z, grid, p0, depth, cam)
        } else {
            volume_from_logits(ctx, &out, &z)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// inpainting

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
        w.load(ctx, "inpaint_label", &label)?;
        let depth = depth_net(ctx, w.size, 0)?;
        w.load(ctx, "inpaint_depth", &depth)?;
        let rgb = rgb_net(ctx, w.size, 0)?;
        w.load(ctx, RgbNet::NAME, &rgb)?;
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
/// the net's fills there cost C_0.02 and cd_l1 on the validation rooms (README).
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
        *self.state.borrow_mut() = Some((view, p));
        Ok(Filled {
            depth: ctx.upload(&vec![0f32; n]),
            attr: ctx.upload(&attr),
            mask: ctx.upload(&fill),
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
                    // GUIDED_REFINE voxels (README: a free residual there cost C_0.02)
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
            attr: f.attr,
            mask: ctx.upload(&mask),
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
            depth: f.depth,
            attr: ctx.upload(&out),
            mask: f.mask,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_weights_are_the_first_root_that_has_the_size() {
        let t = std::env::temp_dir().join(format!("cssc-roots-{}", std::process::id()));
        let (a, b, c) = (t.join("a"), t.join("b"), t.join("c"));
        std::fs::create_dir_all(b.join("tiny")).unwrap();
        std::fs::create_dir_all(c.join("tiny")).unwrap();
        std::fs::create_dir_all(c.join("paper")).unwrap();
        let roots = [a.clone(), b.clone(), c.clone()];
        assert_eq!(Weights::first_of(&roots, Size::Tiny).dir, b.join("tiny"));
        assert_eq!(Weights::first_of(&roots, Size::Paper).dir, c.join("paper"));
        // none has it: the last root's (the source tree's), so errors name that folder
        assert_eq!(
            Weights::first_of(&roots[..2], Size::Paper).dir,
            b.join("paper")
        );
        // the source tree's weights are always the last root
        let r = Weights::roots();
        assert_eq!(
            r.last().unwrap(),
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("weights")
        );
        std::fs::remove_dir_all(&t).unwrap();
    }

    #[test]
    fn rare_classes_give_way_to_the_next_best_common_one() {
        // 10 pixels: class 2 wins 8, class 4 one, class 6 one (whose next best is 5, which
        // wins nowhere, then 2)
        let n = 10;
        let mut p = vec![0.0; CHANNELS * n];
        for i in 0..n {
            p[2 * n + i] = 0.6;
        }
        p[4 * n + 3] = 0.9;
        p[6 * n + 7] = 0.9;
        p[5 * n + 7] = 0.8;
        let l = common_classes(&p, 0.0);
        assert_eq!((l[3], l[7], l[0]), (4, 6, 2));
        let l = common_classes(&p, 0.15);
        assert_eq!(l, vec![2; n], "4 and 6 win 10% each; 5 is not kept either");
    }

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
