//! Segmentation by the net, at its resolution: the input is sampled down to it (nearest),
//! pixels take the best non-empty class among the classes common enough in the image, and the
//! labels are sampled up again.

use crate::complete::stages::Segmenter;
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inputs::{self, image};
use crate::nets::seg::{SegConfig, SegNet};
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::nn::module::Forward;
use crate::nn::tape::Tape;
use anyhow::{bail, Result};

/// Segmentation by the net, at its resolution (the input is sampled down to it and the labels
/// up again, nearest); pixels are labelled with the best non-empty class.
pub struct LearnedSeg {
    pub net: SegNet,
}

impl LearnedSeg {
    pub fn load(ctx: &GpuContext, w: &Weights) -> Result<Self> {
        let net = SegNet::new(ctx, SegConfig::new(w.size), 0)?;
        w.load(ctx, NetId::Seg, &net)?;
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
/// pixels take their best remaining class), chosen on validation rooms (docs/training.md).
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
