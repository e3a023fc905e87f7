//! What the stage nets read: a view's maps turned into input channels (channel-major, one
//! image), shared by training and the learned stages so that the two cannot drift apart.
//!
//! Conventions: color in [0, 1]; depths (splat, `Dc`, targets) in meters times
//! [`DEPTH_SCALE`]; labels one-hot over [`CHANNELS`] (all zero in holes); the hole mask is 1
//! where the splat has no point. The partial convolutions' validity mask is 1 at known pixels
//! and at holes where the projected volume shows a surface (`Dc` nearer than the far plane),
//! so that the guidance reaches the holes it can inform.

use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nn::tape::Var;
use crate::nn::Tensor;
use anyhow::Result;

/// Net depth units per meter.
pub const DEPTH_SCALE: f32 = 0.25;

/// Whether a projected depth `dc` shows a surface: nearer than the far plane `far`, where a
/// ray that hits nothing ends.
pub fn shows_surface(dc: f32, far: f32) -> bool {
    dc < far * 0.999
}

/// Planes of [`View::depth_pre`].
pub const DEPTH_PRE: usize = 6;

/// One view's maps at one resolution, row-major: the splat of the current cloud (depth 0 =
/// hole, color, label) and the projection of `Vc` (`dc` depth, `sc` class probabilities
/// per pixel, [`CHANNELS`] each).
#[derive(Clone, Debug, Default)]
pub struct View {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f32>,
    pub rgb: Vec<[u8; 3]>,
    pub label: Vec<u8>,
    pub dc: Vec<f32>,
    pub sc: Vec<f32>,
    /// Far plane of the projection (m): `Dc` at or beyond it means no surface.
    pub far: f32,
}

/// Crop `(x0, y0, w, h)` of a row-major plane with `k` values per pixel, mirrored
/// left-right when `flip`.
pub fn crop<T: Copy>(
    src: &[T],
    width: usize,
    k: usize,
    (x0, y0, w, h): (usize, usize, usize, usize),
    flip: bool,
) -> Vec<T> {
    let mut out = Vec::with_capacity(w * h * k);
    for y in y0..y0 + h {
        for i in 0..w {
            let x = if flip { x0 + w - 1 - i } else { x0 + i };
            let at = (y * width + x) * k;
            out.extend_from_slice(&src[at..at + k]);
        }
    }
    out
}

impl View {
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    pub fn is_hole(&self, i: usize) -> bool {
        self.depth[i] <= 0.0
    }

    /// Whether `Vc` shows a surface at pixel `i`.
    pub fn guided(&self, i: usize) -> bool {
        shows_surface(self.dc[i], self.far)
    }

    /// The crop `(x0, y0, w, h)`, mirrored left-right when `flip`.
    pub fn crop(&self, r: (usize, usize, usize, usize), flip: bool) -> View {
        let w = self.width;
        View {
            width: r.2,
            height: r.3,
            depth: crop(&self.depth, w, 1, r, flip),
            rgb: crop(&self.rgb, w, 1, r, flip),
            label: crop(&self.label, w, 1, r, flip),
            dc: crop(&self.dc, w, 1, r, flip),
            sc: crop(&self.sc, w, CHANNELS, r, flip),
            far: self.far,
        }
    }

    fn push_color(&self, x: &mut Vec<f32>, holes_zero: bool) {
        for c in 0..3 {
            x.extend((0..self.pixels()).map(|i| {
                if holes_zero && self.is_hole(i) {
                    0.0
                } else {
                    self.rgb[i][c] as f32 / 255.0
                }
            }));
        }
    }

    fn push_depth(&self, x: &mut Vec<f32>) {
        x.extend(self.depth.iter().map(|d| d.max(0.0) * DEPTH_SCALE));
    }

    fn push_dc(&self, x: &mut Vec<f32>) {
        x.extend(self.dc.iter().map(|d| d.min(self.far) * DEPTH_SCALE));
    }

    /// Depth (m) of the rule-based fill of a hole pixel from known depths, the CPU port of
    /// `gather_depth` in `shaders/inpaint.wgsl` (and its test oracle): the mean of the known
    /// pixels on a 5x5 pattern of stride r / 2 around `(x, y)`, the first of r = 2, 4, 8, 16
    /// with any; `None` without one.
    pub fn rule_fill_at(&self, x: usize, y: usize) -> Option<f32> {
        let (w, h) = (self.width as i64, self.height as i64);
        let mut r = 2;
        while r <= 16 {
            let s = r / 2;
            let (mut sum, mut n) = (0.0f32, 0.0f32);
            for dy in -2..=2i64 {
                for dx in -2..=2i64 {
                    let (qx, qy) = (x as i64 + dx * s, y as i64 + dy * s);
                    if qx >= 0 && qy >= 0 && qx < w && qy < h {
                        let d = self.depth[(qy * w + qx) as usize];
                        if d > 0.0 {
                            sum += d;
                            n += 1.0;
                        }
                    }
                }
            }
            if n > 0.0 {
                return Some(sum / n);
            }
            r *= 2;
        }
        None
    }

    /// The depth net's fill plane (m times [`DEPTH_SCALE`]): [`Self::rule_fill_at`] at holes
    /// where `Vc` shows no surface, 0 elsewhere (and where the rule has no depth).
    pub fn fill_plane(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(self.pixels());
        self.push_fill(&mut x);
        x
    }

    fn push_fill(&self, x: &mut Vec<f32>) {
        let w = self.width;
        x.extend((0..self.pixels()).map(|i| {
            if self.is_hole(i) && !self.guided(i) {
                self.rule_fill_at(i % w, i / w).unwrap_or(0.0) * DEPTH_SCALE
            } else {
                0.0
            }
        }));
    }

    fn push_holes(&self, x: &mut Vec<f32>) {
        x.extend((0..self.pixels()).map(|i| self.is_hole(i) as u8 as f32));
    }

    /// The partial convolutions' validity mask (module docs).
    pub fn valid_mask(&self) -> Vec<f32> {
        (0..self.pixels())
            .map(|i| (!self.is_hole(i) || self.guided(i)) as u8 as f32)
            .collect()
    }

    /// The label inpainting's input ([`super::inpaint::LABEL_INPUTS`] channels): the splat's
    /// labels (one-hot), color, depth, `Sc`, `Dc`, the hole mask.
    pub fn label_input(&self) -> Vec<f32> {
        let n = self.pixels();
        let mut x = self.label_pre();
        for c in 0..CHANNELS {
            x.extend((0..n).map(|i| self.sc[i * CHANNELS + c]));
        }
        self.push_dc(&mut x);
        self.push_holes(&mut x);
        x
    }

    /// The label inpainting's first channels, from the splat alone: labels (one-hot),
    /// color, depth.
    pub fn label_pre(&self) -> Vec<f32> {
        let n = self.pixels();
        let mut x = Vec::with_capacity(super::inpaint::LABEL_INPUTS * n);
        for c in 0..CHANNELS {
            x.extend(
                (0..n).map(|i| (!self.is_hole(i) && self.label[i] as usize == c) as u8 as f32),
            );
        }
        self.push_color(&mut x, true);
        self.push_depth(&mut x);
        x
    }

    /// The depth plane (m times [`DEPTH_SCALE`], holes 0).
    pub fn depth_plane(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(self.pixels());
        self.push_depth(&mut x);
        x
    }

    /// The depth inpainting's input ([`super::inpaint::DEPTH_INPUTS`] channels):
    /// [`Self::depth_pre`], the inpainted label probabilities `s_hat` ([`CHANNELS`] planes),
    /// [`Self::holes`].
    pub fn depth_input(&self, s_hat: &[f32]) -> Vec<f32> {
        [self.depth_pre(), s_hat.to_vec(), self.holes()].concat()
    }

    /// The depth inpainting's first [`DEPTH_PRE`] channels: depth, color, `Dc`, the rule's
    /// fill at unguided holes ([`Self::fill_plane`]).
    pub fn depth_pre(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(DEPTH_PRE * self.pixels());
        self.push_depth(&mut x);
        self.push_color(&mut x, true);
        self.push_dc(&mut x);
        self.push_fill(&mut x);
        x
    }

    /// The hole mask plane.
    pub fn holes(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(self.pixels());
        self.push_holes(&mut x);
        x
    }

    /// The `Dc` plane.
    pub fn dc_plane(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(self.pixels());
        self.push_dc(&mut x);
        x
    }

    /// The known colors (3 planes, holes 0).
    pub fn color_planes(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(3 * self.pixels());
        self.push_color(&mut x, true);
        x
    }

    /// The color inpainting's inputs: [`Self::color_planes`] and the guidance
    /// ([`super::inpaint_rgb::RGB_GUIDE`] planes: `Dc`, `s_hat`, the hole mask).
    pub fn rgb_input(&self, s_hat: &[f32]) -> (Vec<f32>, Vec<f32>) {
        (
            self.color_planes(),
            [self.dc_plane(), s_hat.to_vec(), self.holes()].concat(),
        )
    }

    /// Mask of the known pixels (the color net's partial convolutions see only known color).
    pub fn known_mask(&self) -> Vec<f32> {
        (0..self.pixels())
            .map(|i| !self.is_hole(i) as u8 as f32)
            .collect()
    }
}

/// The segmentation net's input: color (3 planes, centred on 0) and depth (m times
/// [`DEPTH_SCALE`], 0 = missing).
pub fn seg_input(rgb: &[[u8; 3]], depth: &[f32]) -> Vec<f32> {
    let mut x = Vec::with_capacity(4 * rgb.len());
    for c in 0..3 {
        x.extend(rgb.iter().map(|p| p[c] as f32 / 255.0 - 0.5));
    }
    x.extend(depth.iter().map(|d| d.max(0.0) * DEPTH_SCALE));
    x
}

/// Probabilities (C planes of `n` pixels) of one image of logits (C planes), by pixel.
pub fn softmax_planes(logits: &[f32], c: usize) -> Vec<f32> {
    let n = logits.len() / c;
    let mut out = vec![0.0; logits.len()];
    for i in 0..n {
        let m = (0..c).map(|k| logits[k * n + i]).fold(f32::MIN, f32::max);
        let s: f32 = (0..c).map(|k| (logits[k * n + i] - m).exp()).sum();
        for k in 0..c {
            out[k * n + i] = (logits[k * n + i] - m).exp() / s;
        }
    }
    out
}

/// Arg-max class per pixel of C planes, over classes `from..C`.
pub fn argmax_planes(planes: &[f32], c: usize, from: usize) -> Vec<u8> {
    let allowed: Vec<bool> = (0..c).map(|k| k >= from).collect();
    argmax_planes_among(planes, &allowed)
}

/// Arg-max class per pixel of `allowed.len()` planes, over the classes `allowed` marks (the
/// last of equal ones; 0 where none is allowed).
pub fn argmax_planes_among(planes: &[f32], allowed: &[bool]) -> Vec<u8> {
    let c = allowed.len();
    let n = planes.len() / c;
    (0..n)
        .map(|i| {
            (0..c)
                .filter(|&k| allowed[k])
                .max_by(|&a, &b| planes[a * n + i].total_cmp(&planes[b * n + i]))
                .unwrap_or(0) as u8
        })
        .collect()
}

/// One image's planes as a (1, C, H, W) constant.
pub fn image(ctx: &GpuContext, data: &[f32], h: usize, w: usize) -> Result<Var> {
    let c = data.len() / (h * w);
    Ok(Var::constant(Tensor::from_slice(ctx, &[1, c, h, w], data)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_and_flip_pick_the_right_pixels() {
        // 4x2 image with values = index
        let src: Vec<u32> = (0..8).collect();
        assert_eq!(crop(&src, 4, 1, (1, 0, 2, 2), false), vec![1, 2, 5, 6]);
        assert_eq!(crop(&src, 4, 1, (1, 0, 2, 2), true), vec![2, 1, 6, 5]);
        let two: Vec<u32> = (0..16).collect();
        assert_eq!(crop(&two, 4, 2, (3, 1, 1, 1), false), vec![14, 15]);
    }

    #[test]
    fn label_input_has_its_channels_in_order() {
        let v = View {
            width: 2,
            height: 1,
            depth: vec![2.0, 0.0],
            rgb: vec![[255, 0, 0], [9, 9, 9]],
            label: vec![3, 5],
            dc: vec![1.0, 6.0],
            sc: [vec![0.0; CHANNELS], vec![1.0 / CHANNELS as f32; CHANNELS]].concat(),
            far: 6.0,
        };
        let x = v.label_input();
        assert_eq!(x.len(), super::super::inpaint::LABEL_INPUTS * 2);
        assert_eq!(x[3 * 2], 1.0); // label 3 at pixel 0
        assert_eq!(x[5 * 2 + 1], 0.0); // the hole's label is not shown
        assert_eq!(x[CHANNELS * 2], 1.0); // red of pixel 0
        assert_eq!(x[(CHANNELS + 3) * 2], 0.5); // depth 2 m
        assert_eq!(*x.last().unwrap(), 1.0); // pixel 1 is a hole
        assert_eq!(v.valid_mask(), vec![1.0, 0.0]); // Dc at the far plane: no guidance
    }
}
