//! The per-stage figures of the seed's Tables 5/6: label accuracy and IoU, depth L1 and RMSE,
//! color L1, PSNR and SSIM, all over the pixels a mask selects (the holes), and SSCNet's voxel
//! IoU per class. Accumulators add over images so that a split's figure weighs every pixel
//! alike.

use crate::labels::CHANNELS;

/// A confusion matrix over the classes (row = truth, column = prediction).
#[derive(Clone, Debug)]
pub struct Confusion {
    pub m: Vec<[u64; CHANNELS]>,
}

impl Default for Confusion {
    fn default() -> Self {
        Confusion {
            m: vec![[0; CHANNELS]; CHANNELS],
        }
    }
}

impl Confusion {
    pub fn add(&mut self, truth: u8, pred: u8) {
        self.m[(truth as usize).min(CHANNELS - 1)][(pred as usize).min(CHANNELS - 1)] += 1;
    }

    pub fn total(&self) -> u64 {
        self.m.iter().flatten().sum()
    }

    /// Share of correct labels.
    pub fn accuracy(&self) -> f64 {
        let right: u64 = (0..CHANNELS).map(|c| self.m[c][c]).sum();
        right as f64 / self.total().max(1) as f64
    }

    /// IoU of class `c`, `None` where it occurs in neither truth nor prediction.
    pub fn iou(&self, c: usize) -> Option<f64> {
        let tp = self.m[c][c];
        let truth: u64 = self.m[c].iter().sum();
        let pred: u64 = (0..CHANNELS).map(|r| self.m[r][c]).sum();
        let union = truth + pred - tp;
        (union > 0).then(|| tp as f64 / union as f64)
    }

    /// Mean IoU over classes `1..` that occur.
    pub fn mean_iou(&self) -> f64 {
        let v: Vec<f64> = (1..CHANNELS).filter_map(|c| self.iou(c)).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }
}

/// Sums for L1 and RMSE over masked pixels.
#[derive(Clone, Debug, Default)]
pub struct Errors {
    pub abs: f64,
    pub sq: f64,
    pub n: u64,
}

impl Errors {
    pub fn add(&mut self, pred: f32, truth: f32) {
        let e = (pred - truth) as f64;
        self.abs += e.abs();
        self.sq += e * e;
        self.n += 1;
    }

    pub fn l1(&self) -> f64 {
        self.abs / self.n.max(1) as f64
    }

    pub fn rmse(&self) -> f64 {
        (self.sq / self.n.max(1) as f64).sqrt()
    }

    /// PSNR for values in [0, 1].
    pub fn psnr(&self) -> f64 {
        let mse = self.sq / self.n.max(1) as f64;
        10.0 * (1.0 / mse.max(1e-12)).log10()
    }
}

/// SSIM (7x7 box windows, constants of Wang et al. for values in [0, 1]) of two color images
/// (row-major, [0, 1]), averaged over the channels, per pixel.
pub fn ssim_map(a: &[[f32; 3]], b: &[[f32; 3]], w: usize, h: usize) -> Vec<f32> {
    const R: i64 = 3;
    let (c1, c2) = (0.01f64 * 0.01, 0.03f64 * 0.03);
    let mut out = vec![0f32; w * h];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let mut s = 0.0;
            for ch in 0..3 {
                let (mut ma, mut mb, mut aa, mut bb, mut ab, mut n) =
                    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
                for dy in -R..=R {
                    for dx in -R..=R {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                            continue;
                        }
                        let i = yy as usize * w + xx as usize;
                        let (p, q) = (a[i][ch] as f64, b[i][ch] as f64);
                        ma += p;
                        mb += q;
                        aa += p * p;
                        bb += q * q;
                        ab += p * q;
                        n += 1.0;
                    }
                }
                let (ma, mb) = (ma / n, mb / n);
                let (va, vb, cov) = (aa / n - ma * ma, bb / n - mb * mb, ab / n - ma * mb);
                s += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                    / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            }
            out[y as usize * w + x as usize] = (s / 3.0) as f32;
        }
    }
    out
}

/// Color figures over masked pixels: L1 (per channel, [0, 1]), PSNR, mean SSIM.
#[derive(Clone, Debug, Default)]
pub struct ColorErrors {
    pub err: Errors,
    pub ssim_sum: f64,
    pub ssim_n: u64,
}

impl ColorErrors {
    /// Add one image: prediction and truth ([0, 1] colors) and the mask of pixels to judge.
    pub fn add(
        &mut self,
        pred: &[[f32; 3]],
        truth: &[[f32; 3]],
        mask: &[bool],
        w: usize,
        h: usize,
    ) {
        if !mask.iter().any(|&m| m) {
            return;
        }
        let s = ssim_map(pred, truth, w, h);
        for i in 0..w * h {
            if mask[i] {
                for c in 0..3 {
                    self.err.add(pred[i][c], truth[i][c]);
                }
                self.ssim_sum += s[i] as f64;
                self.ssim_n += 1;
            }
        }
    }

    pub fn ssim(&self) -> f64 {
        self.ssim_sum / self.ssim_n.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confusion_iou_and_accuracy() {
        let mut c = Confusion::default();
        // truth 1 twice (one right), truth 2 once predicted 1
        c.add(1, 1);
        c.add(1, 3);
        c.add(2, 1);
        assert!((c.accuracy() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(c.iou(1), Some(1.0 / 3.0));
        assert_eq!(c.iou(2), Some(0.0));
        assert_eq!(c.iou(5), None);
        assert!((c.mean_iou() - (1.0 / 3.0) / 3.0).abs() < 1e-12);
    }

    #[test]
    fn ssim_is_one_for_equal_images_and_psnr_grows_with_accuracy() {
        let a: Vec<[f32; 3]> = (0..64).map(|i| [i as f32 / 64.0, 0.5, 0.2]).collect();
        let s = ssim_map(&a, &a, 8, 8);
        assert!(s.iter().all(|&v| (v - 1.0).abs() < 1e-6));
        let b: Vec<[f32; 3]> = a.iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect();
        assert!(ssim_map(&a, &b, 8, 8).iter().all(|&v| v < 1.0));
        let (mut near, mut far) = (Errors::default(), Errors::default());
        near.add(0.5, 0.51);
        far.add(0.5, 0.6);
        assert!(near.psnr() > far.psnr());
        assert!((far.rmse() - 0.1).abs() < 1e-6);
    }
}
