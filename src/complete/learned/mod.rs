//! The learned stages: the segmentation net ([`seg`]), SSCNet volume completion
//! ([`volume`]) and the three inpainting nets ([`inpaint`]) behind the same traits as the
//! non-learned stages, with weights from `weights/<size>/<net>.safetensors` (SPEC.md,
//! [`crate::nets::weights`]), and [`stages`], which picks a run's stages.
//!
//! How it works: each stage reads its maps back to the host (a step view is 320x240 at `tiny`,
//! so this costs a few milliseconds), turns them into the net's channels with
//! [`crate::nets::inputs`] (the functions training uses), runs the net on an inference tape
//! and uploads the result in the layout the scheduler expects.

pub mod inpaint;
pub mod seg;
pub mod volume;

pub use inpaint::LearnedInpaint;
pub use seg::LearnedSeg;
pub use volume::{LearnedVolume, SSCNET_EXTENT};

use super::stages::{GivenLabels, Segmenter, StageChoice, Stages};
use crate::formats::png::LabelImage;
use crate::gpu::GpuContext;
use crate::nets::weights::Weights;
use crate::nets::NetId;
use anyhow::{bail, Result};

/// The stages of a run: `choice` (default: learned where every weights file is there, else
/// classical). Without a label image the segmentation net labels the input (it has no
/// classical counterpart, so the classical stages use it too when its weights exist).
pub fn stages(
    ctx: &GpuContext,
    choice: Option<StageChoice>,
    w: &Weights,
    labels: Option<LabelImage>,
) -> Result<Stages> {
    let missing = w.missing();
    let choice = StageChoice::resolve(choice, &missing);
    let from = Some(w.dir.display().to_string());
    // the segmenter, and whether it is the net (so the run reads the weights folder)
    let segmenter = |labels: Option<LabelImage>| -> Result<(Box<dyn Segmenter>, bool)> {
        Ok(match labels {
            Some(l) => (Box::new(GivenLabels(Some(l))), false),
            None if w.has(NetId::Seg) => (Box::new(LearnedSeg::load(ctx, w)?), true),
            None => (Box::new(GivenLabels(None)), false),
        })
    };
    match choice {
        StageChoice::Classical => {
            let mut s = Stages::classical(None);
            let net;
            (s.segmenter, net) = segmenter(labels)?;
            if net {
                s.weights = from;
            }
            Ok(s)
        }
        StageChoice::Learned => {
            if !missing.is_empty() {
                let names: Vec<&str> = missing.iter().map(|n| n.file_stem()).collect();
                bail!(
                    "{}: no weights for {} (train them with `cssc train`, or use --stages classical)",
                    w.dir.display(),
                    names.join(", ")
                );
            }
            Ok(Stages {
                segmenter: segmenter(labels)?.0,
                volume: Box::new(LearnedVolume::load(ctx, w)?),
                inpainter: Box::new(LearnedInpaint::load(ctx, w)?),
                weights: from,
            })
        }
    }
}
