//! Float64 reference of partial convolution ([`pconv`](super::pconv)), built on the convolution reference.
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

/// Partial convolution 2-D with a one-channel mask (N, 1, H, W): (y, new mask). Built on the
/// convolution reference; `ie = [1, H, W]`.
pub fn forward(
    s: &super::conv::ConvSpec,
    n: usize,
    ie: [usize; 3],
    x: &[f32],
    m: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
) -> (Vec<f64>, Vec<f64>) {
    let (ratio, valid) = pconv_mask(s, n, ie, m);
    let masked = mask_channels(x, m, n, s.in_ch, ie[1] * ie[2]);
    let raw = super::conv_cpu::forward(s, n, ie, &masked, w, None);
    let po = ratio.len() / n;
    let y = (0..raw.len())
        .map(|i| {
            let (c, j) = ((i / po) % s.out_ch, (i / (po * s.out_ch)) * po + i % po);
            (raw[i] * ratio[j] + b.map_or(0.0, |b| b[c] as f64)) * valid[j]
        })
        .collect();
    (y, valid)
}

/// Partial convolution backward: (dx, dW, db).
pub fn backward(
    s: &super::conv::ConvSpec,
    n: usize,
    ie: [usize; 3],
    x: &[f32],
    m: &[f32],
    w: &[f32],
    dy: &[f32],
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (ratio, valid) = pconv_mask(s, n, ie, m);
    let po = ratio.len() / n;
    let j = |i: usize| (i / (po * s.out_ch)) * po + i % po;
    let draw: Vec<f32> = (0..dy.len())
        .map(|i| (dy[i] as f64 * ratio[j(i)] * valid[j(i)]) as f32)
        .collect();
    let masked = mask_channels(x, m, n, s.in_ch, ie[1] * ie[2]);
    let (dw, _) = super::conv_cpu::backward_weight(s, n, ie, &masked, &draw);
    let dxm = super::conv_cpu::backward_data(s, n, ie, &draw, w);
    let p = ie[1] * ie[2];
    let dx = (0..dxm.len())
        .map(|i| dxm[i] * m[(i / (p * s.in_ch)) * p + i % p] as f64)
        .collect();
    let db = (0..s.out_ch)
        .map(|c| {
            (0..dy.len())
                .filter(|i| (i / po) % s.out_ch == c)
                .map(|i| dy[i] as f64 * valid[j(i)])
                .sum()
        })
        .collect();
    (dx, dw, db)
}

fn mask_channels(x: &[f32], m: &[f32], n: usize, c: usize, p: usize) -> Vec<f32> {
    (0..n * c * p)
        .map(|i| x[i] * m[(i / (p * c)) * p + i % p])
        .collect()
}

/// Per output position: (taps / window mask sum, 1) where the window has a valid pixel, else (0, 0).
fn pconv_mask(
    s: &super::conv::ConvSpec,
    n: usize,
    ie: [usize; 3],
    m: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    let o = s.out_dims(ie).expect("kernel fits");
    let (h, w) = (ie[1], ie[2]);
    let mut ratio = Vec::new();
    let mut valid = Vec::new();
    for b in 0..n {
        for oy in 0..o[1] {
            for ox in 0..o[2] {
                let mut sum = 0.0;
                for ky in 0..s.kernel[1] {
                    for kx in 0..s.kernel[2] {
                        let iy = (oy * s.stride[1] + ky * s.dilation[1]) as i64 - s.pad[1] as i64;
                        let ix = (ox * s.stride[2] + kx * s.dilation[2]) as i64 - s.pad[2] as i64;
                        if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                            sum += m[(b * h + iy as usize) * w + ix as usize] as f64;
                        }
                    }
                }
                let ok = sum > 0.0;
                ratio.push(if ok {
                    (s.kernel[1] * s.kernel[2]) as f64 / sum
                } else {
                    0.0
                });
                valid.push(ok as u8 as f64);
            }
        }
    }
    (ratio, valid)
}
