//! Float64 references of every NN layer but convolution (that is [`conv_cpu`](super::conv_cpu)),
//! written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences.
//!
//! Shapes follow the GPU side: `n, c` and the spatial extent `e = [D, H, W]`.

use super::elementwise::Activation;
use super::optim::Adam;
use super::pool::Window;

fn plane(e: [usize; 3]) -> usize {
    e.iter().product()
}

pub fn act(f: Activation, x: &[f64]) -> Vec<f64> {
    x.iter().map(|&v| f.f64(v)).collect()
}

pub fn act_backward(f: Activation, x: &[f64], dy: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(dy)
        .map(|(&v, &g)| {
            g * match f {
                Activation::Relu => (v > 0.0) as u8 as f64,
                Activation::LeakyRelu(a) => {
                    if v > 0.0 {
                        1.0
                    } else {
                        a as f64
                    }
                }
                Activation::Sigmoid => {
                    let s = f.f64(v);
                    s * (1.0 - s)
                }
                Activation::Tanh => 1.0 - v.tanh().powi(2),
            }
        })
        .collect()
}

/// The input positions of window `o` (flat output index within a plane), padding left out.
fn window(w: &Window, i: [usize; 3], o: [usize; 3], oi: usize) -> Vec<usize> {
    let (ox, oy, oz) = (oi % o[2], (oi / o[2]) % o[1], oi / (o[2] * o[1]));
    let mut v = Vec::new();
    for kz in 0..w.kernel[0] {
        for ky in 0..w.kernel[1] {
            for kx in 0..w.kernel[2] {
                let z = (oz * w.stride[0] + kz) as i64 - w.pad[0] as i64;
                let y = (oy * w.stride[1] + ky) as i64 - w.pad[1] as i64;
                let x = (ox * w.stride[2] + kx) as i64 - w.pad[2] as i64;
                if z >= 0
                    && y >= 0
                    && x >= 0
                    && (z as usize) < i[0]
                    && (y as usize) < i[1]
                    && (x as usize) < i[2]
                {
                    v.push((z as usize * i[1] + y as usize) * i[2] + x as usize);
                }
            }
        }
    }
    v
}

/// Max pooling: (y, arg-max position per output).
pub fn max_pool(x: &[f64], nc: usize, i: [usize; 3], w: &Window) -> (Vec<f64>, Vec<usize>) {
    let o = w.out_dims(i).expect("window fits");
    let (pi, po) = (plane(i), plane(o));
    let mut y = Vec::with_capacity(nc * po);
    let mut arg = Vec::with_capacity(nc * po);
    for b in 0..nc {
        for oi in 0..po {
            let mut best = (f64::NEG_INFINITY, 0);
            for q in window(w, i, o, oi) {
                if x[b * pi + q] > best.0 {
                    best = (x[b * pi + q], q);
                }
            }
            y.push(best.0);
            arg.push(best.1);
        }
    }
    (y, arg)
}

pub fn max_pool_backward(
    dy: &[f64],
    arg: &[usize],
    nc: usize,
    i: [usize; 3],
    w: &Window,
) -> Vec<f64> {
    let o = w.out_dims(i).expect("window fits");
    let (pi, po) = (plane(i), plane(o));
    let mut dx = vec![0.0; nc * pi];
    for b in 0..nc {
        for oi in 0..po {
            dx[b * pi + arg[b * po + oi]] += dy[b * po + oi];
        }
    }
    dx
}

pub fn avg_pool(x: &[f64], nc: usize, i: [usize; 3], w: &Window) -> Vec<f64> {
    let o = w.out_dims(i).expect("window fits");
    let (pi, po) = (plane(i), plane(o));
    let k = plane(w.kernel) as f64;
    (0..nc * po)
        .map(|j| {
            window(w, i, o, j % po)
                .iter()
                .map(|q| x[(j / po) * pi + q])
                .sum::<f64>()
                / k
        })
        .collect()
}

pub fn avg_pool_backward(dy: &[f64], nc: usize, i: [usize; 3], w: &Window) -> Vec<f64> {
    let o = w.out_dims(i).expect("window fits");
    let (pi, po) = (plane(i), plane(o));
    let k = plane(w.kernel) as f64;
    let mut dx = vec![0.0; nc * pi];
    for j in 0..nc * po {
        for q in window(w, i, o, j % po) {
            dx[(j / po) * pi + q] += dy[j] / k;
        }
    }
    dx
}

pub fn upsample(x: &[f64], nc: usize, i: [usize; 3], f: [usize; 3]) -> Vec<f64> {
    let o = [i[0] * f[0], i[1] * f[1], i[2] * f[2]];
    let mut y = Vec::with_capacity(nc * plane(o));
    for b in 0..nc {
        for z in 0..o[0] {
            for yy in 0..o[1] {
                for xx in 0..o[2] {
                    y.push(x[b * plane(i) + ((z / f[0]) * i[1] + yy / f[1]) * i[2] + xx / f[2]]);
                }
            }
        }
    }
    y
}

pub fn upsample_backward(dy: &[f64], nc: usize, i: [usize; 3], f: [usize; 3]) -> Vec<f64> {
    let o = [i[0] * f[0], i[1] * f[1], i[2] * f[2]];
    let mut dx = vec![0.0; nc * plane(i)];
    for b in 0..nc {
        for z in 0..o[0] {
            for yy in 0..o[1] {
                for xx in 0..o[2] {
                    dx[b * plane(i) + ((z / f[0]) * i[1] + yy / f[1]) * i[2] + xx / f[2]] +=
                        dy[b * plane(o) + (z * o[1] + yy) * o[2] + xx];
                }
            }
        }
    }
    dx
}

/// View max pooling of (N*V, E) rows: (y (N, E), arg-max view).
pub fn view_max(x: &[f64], n: usize, views: usize) -> (Vec<f64>, Vec<usize>) {
    let e = x.len() / (n * views);
    let mut y = vec![f64::NEG_INFINITY; n * e];
    let mut arg = vec![0; n * e];
    for b in 0..n {
        for v in 0..views {
            for k in 0..e {
                let val = x[(b * views + v) * e + k];
                if val > y[b * e + k] {
                    y[b * e + k] = val;
                    arg[b * e + k] = v;
                }
            }
        }
    }
    (y, arg)
}

/// Gradient of [`view_max`] for (N, E) output gradients: (N*V, E).
pub fn view_max_backward(dy: &[f64], arg: &[usize], n: usize, views: usize) -> Vec<f64> {
    let e = dy.len() / n;
    let mut dx = vec![0.0; dy.len() * views];
    for b in 0..n {
        for k in 0..e {
            dx[(b * views + arg[b * e + k]) * e + k] = dy[b * e + k];
        }
    }
    dx
}

/// Batch norm in training mode: (y, mean, invstd) with the biased variance.
pub fn batchnorm(
    x: &[f64],
    n: usize,
    c: usize,
    p: usize,
    gamma: &[f64],
    beta: &[f64],
    eps: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let m = (n * p) as f64;
    let at = |b: usize, ch: usize, q: usize| (b * c + ch) * p + q;
    let mut mean = vec![0.0; c];
    let mut inv = vec![0.0; c];
    for ch in 0..c {
        let vals: Vec<f64> = (0..n)
            .flat_map(|b| (0..p).map(move |q| (b, q)))
            .map(|(b, q)| x[at(b, ch, q)])
            .collect();
        let mu = vals.iter().sum::<f64>() / m;
        let var = vals.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / m;
        mean[ch] = mu;
        inv[ch] = 1.0 / (var + eps).sqrt();
    }
    let y = (0..x.len())
        .map(|i| {
            let ch = (i / p) % c;
            gamma[ch] * (x[i] - mean[ch]) * inv[ch] + beta[ch]
        })
        .collect();
    (y, mean, inv)
}

/// Batch norm backward in training mode: (dx, dgamma, dbeta).
pub fn batchnorm_backward(
    x: &[f64],
    dy: &[f64],
    n: usize,
    c: usize,
    p: usize,
    gamma: &[f64],
    eps: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (_, mean, inv) = batchnorm(x, n, c, p, gamma, &vec![0.0; c], eps);
    let m = (n * p) as f64;
    let mut sdy = vec![0.0; c];
    let mut sdyx = vec![0.0; c];
    for i in 0..x.len() {
        let ch = (i / p) % c;
        sdy[ch] += dy[i];
        sdyx[ch] += dy[i] * (x[i] - mean[ch]) * inv[ch];
    }
    let dx = (0..x.len())
        .map(|i| {
            let ch = (i / p) % c;
            let xh = (x[i] - mean[ch]) * inv[ch];
            gamma[ch] * inv[ch] * (dy[i] - sdy[ch] / m - xh * sdyx[ch] / m)
        })
        .collect();
    (dx, sdyx, sdy)
}

pub fn linear(x: &[f64], w: &[f64], b: Option<&[f64]>, n: usize, i: usize, o: usize) -> Vec<f64> {
    (0..n * o)
        .map(|e| {
            (0..i)
                .map(|k| x[(e / o) * i + k] * w[(e % o) * i + k])
                .sum::<f64>()
                + b.map_or(0.0, |b| b[e % o])
        })
        .collect()
}

/// (dx, dW, db).
pub fn linear_backward(
    x: &[f64],
    w: &[f64],
    dy: &[f64],
    n: usize,
    i: usize,
    o: usize,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let dx = (0..n * i)
        .map(|e| (0..o).map(|k| dy[(e / i) * o + k] * w[k * i + e % i]).sum())
        .collect();
    let dw = (0..o * i)
        .map(|e| (0..n).map(|b| dy[b * o + e / i] * x[b * i + e % i]).sum())
        .collect();
    let db = (0..o)
        .map(|k| (0..n).map(|b| dy[b * o + k]).sum())
        .collect();
    (dx, dw, db)
}

/// Weighted cross-entropy (PyTorch's mean over weights) of logits (N, C, P): (loss, dL/dz).
pub fn cross_entropy(
    z: &[f64],
    labels: &[usize],
    weights: &[f64],
    ignore: usize,
    n: usize,
    c: usize,
    p: usize,
) -> (f64, Vec<f64>) {
    let mut total = 0.0;
    let mut wsum = 0.0;
    let mut grad = vec![0.0; z.len()];
    for b in 0..n {
        for q in 0..p {
            let t = labels[b * p + q];
            if t == ignore || t >= c {
                continue;
            }
            let zs: Vec<f64> = (0..c).map(|k| z[(b * c + k) * p + q]).collect();
            let mx = zs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let s: f64 = zs.iter().map(|v| (v - mx).exp()).sum();
            total += weights[t] * (s.ln() + mx - zs[t]);
            wsum += weights[t];
            for k in 0..c {
                grad[(b * c + k) * p + q] =
                    weights[t] * ((zs[k] - mx).exp() / s - (k == t) as u8 as f64);
            }
        }
    }
    if wsum > 0.0 {
        grad.iter_mut().for_each(|g| *g /= wsum);
        (total / wsum, grad)
    } else {
        (0.0, grad)
    }
}

/// Masked L1 with a mask of `mc` channels broadcast over `c`: (loss, dL/da).
pub fn l1_masked(
    a: &[f64],
    b: &[f64],
    m: &[f64],
    c: usize,
    p: usize,
    mc: usize,
) -> (f64, Vec<f64>) {
    let mask = |i: usize| m[((i / (p * c)) * mc + ((i / p) % c) % mc) * p + i % p];
    let msum: f64 = (0..a.len()).map(mask).sum();
    let loss: f64 = (0..a.len()).map(|i| (a[i] - b[i]).abs() * mask(i)).sum();
    if msum <= 0.0 {
        return (0.0, vec![0.0; a.len()]);
    }
    let grad = (0..a.len())
        .map(|i| (a[i] - b[i]).signum() * ((a[i] - b[i]) != 0.0) as u8 as f64 * mask(i) / msum)
        .collect();
    (loss / msum, grad)
}

fn sample_taps(grid: &[f64], g: usize, h: usize, w: usize) -> (i64, i64, f64, f64) {
    let ix = ((grid[2 * g] + 1.0) * w as f64 - 1.0) / 2.0;
    let iy = ((grid[2 * g + 1] + 1.0) * h as f64 - 1.0) / 2.0;
    let (x0, y0) = (ix.floor(), iy.floor());
    (x0 as i64, y0 as i64, ix - x0, iy - y0)
}

fn texel(x: &[f64], base: usize, h: usize, w: usize, xx: i64, yy: i64) -> f64 {
    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
        0.0
    } else {
        x[base + yy as usize * w + xx as usize]
    }
}

/// Bilinear grid sampling (align_corners = false, zero padding).
pub fn grid_sample(
    x: &[f64],
    grid: &[f64],
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
) -> Vec<f64> {
    let po = ho * wo;
    (0..n * c * po)
        .map(|i| {
            let (o, nc) = (i % po, i / po);
            let (x0, y0, fx, fy) = sample_taps(grid, (nc / c) * po + o, h, w);
            let t = |dx: i64, dy: i64| texel(x, nc * h * w, h, w, x0 + dx, y0 + dy);
            (t(0, 0) * (1.0 - fx) + t(1, 0) * fx) * (1.0 - fy)
                + (t(0, 1) * (1.0 - fx) + t(1, 1) * fx) * fy
        })
        .collect()
}

/// (dx, dgrid).
pub fn grid_sample_backward(
    x: &[f64],
    grid: &[f64],
    dy: &[f64],
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
) -> (Vec<f64>, Vec<f64>) {
    let po = ho * wo;
    let mut dx = vec![0.0; x.len()];
    let mut dg = vec![0.0; grid.len()];
    for (i, &gi) in dy.iter().enumerate().take(n * c * po) {
        let (o, nc) = (i % po, i / po);
        let g = (nc / c) * po + o;
        let (x0, y0, fx, fy) = sample_taps(grid, g, h, w);
        let base = nc * h * w;
        let mut put = |dxx: i64, dyy: i64, v: f64| {
            let (xx, yy) = (x0 + dxx, y0 + dyy);
            if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                dx[base + yy as usize * w + xx as usize] += v;
            }
        };
        put(0, 0, gi * (1.0 - fx) * (1.0 - fy));
        put(1, 0, gi * fx * (1.0 - fy));
        put(0, 1, gi * (1.0 - fx) * fy);
        put(1, 1, gi * fx * fy);
        let t = |dxx: i64, dyy: i64| texel(x, base, h, w, x0 + dxx, y0 + dyy);
        dg[2 * g] +=
            gi * ((t(1, 0) - t(0, 0)) * (1.0 - fy) + (t(1, 1) - t(0, 1)) * fy) * w as f64 / 2.0;
        dg[2 * g + 1] +=
            gi * ((t(0, 1) - t(0, 0)) * (1.0 - fx) + (t(1, 1) - t(1, 0)) * fx) * h as f64 / 2.0;
    }
    (dx, dg)
}

/// One Adam / AdamW step on (param, m, v) in place.
pub fn adam_step(
    a: &Adam,
    t: u32,
    clip: f64,
    p: &mut [f64],
    g: &[f64],
    m: &mut [f64],
    v: &mut [f64],
) {
    let (b1, b2) = (a.beta1 as f64, a.beta2 as f64);
    let (lr, wd) = (a.lr as f64, a.weight_decay as f64);
    for i in 0..p.len() {
        let mut gi = g[i] * clip;
        if a.decoupled {
            p[i] *= 1.0 - lr * wd;
        } else {
            gi += wd * p[i];
        }
        m[i] = b1 * m[i] + (1.0 - b1) * gi;
        v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
        let mh = m[i] / (1.0 - b1.powi(t as i32));
        let vh = v[i] / (1.0 - b2.powi(t as i32));
        p[i] -= lr * mh / (vh.sqrt() + a.eps as f64);
    }
}

/// Partial convolution 2-D with a one-channel mask (N, 1, H, W): (y, new mask). Built on the
/// convolution reference; `ie = [1, H, W]`.
pub fn pconv(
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
pub fn pconv_backward(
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
