//! Float64 reference of [`conv`](super::conv): forward, backward-data, backward-weight, written
//! as plain loops over output rows (rayon over output planes), independent of the GPU blocking.

use super::conv::ConvSpec;
use rayon::prelude::*;

/// One run of positions for a tap: output index `o + k`, input index `i + k * step`, k < len.
struct Run {
    o: usize,
    i: usize,
    len: usize,
}

/// The runs of (output, input) pairs of tap `t` for spatial extents `ie` -> `oe`.
fn runs(s: &ConvSpec, t: usize, ie: [usize; 3], oe: [usize; 3]) -> Vec<Run> {
    let kx = t % s.kernel[2];
    let ky = (t / s.kernel[2]) % s.kernel[1];
    let kz = t / (s.kernel[2] * s.kernel[1]);
    let at = |o: usize, a: usize, k: usize| -> Option<usize> {
        let v = (o * s.stride[a] + k * s.dilation[a]) as i64 - s.pad[a] as i64;
        (v >= 0 && (v as usize) < ie[a]).then_some(v as usize)
    };
    let mut out = Vec::new();
    for oz in 0..oe[0] {
        let Some(iz) = at(oz, 0, kz) else { continue };
        for oy in 0..oe[1] {
            let Some(iy) = at(oy, 1, ky) else { continue };
            let valid: Vec<usize> = (0..oe[2]).filter(|&ox| at(ox, 2, kx).is_some()).collect();
            if let (Some(&lo), Some(&hi)) = (valid.first(), valid.last()) {
                out.push(Run {
                    o: (oz * oe[1] + oy) * oe[2] + lo,
                    i: (iz * ie[1] + iy) * ie[2] + at(lo, 2, kx).unwrap(),
                    len: hi - lo + 1,
                });
            }
        }
    }
    out
}

/// `y = conv(x, w) + b` for batch `n` and input extent `ie`.
pub fn forward(
    s: &ConvSpec,
    n: usize,
    ie: [usize; 3],
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
) -> Vec<f64> {
    let oe = s.out_dims(ie).expect("kernel fits");
    let (pi, po, t_n) = (
        ie.iter().product::<usize>(),
        oe.iter().product::<usize>(),
        s.taps(),
    );
    let all: Vec<Vec<Run>> = (0..t_n).map(|t| runs(s, t, ie, oe)).collect();
    let mut y = vec![0.0f64; n * s.out_ch * po];
    let step = s.stride[2];
    y.par_chunks_mut(po).enumerate().for_each(|(no, out)| {
        let (bn, oc) = (no / s.out_ch, no % s.out_ch);
        out.fill(b.map_or(0.0, |b| b[oc] as f64));
        for ic in 0..s.in_ch {
            let xp = &x[(bn * s.in_ch + ic) * pi..][..pi];
            for (t, rs) in all.iter().enumerate() {
                let wv = w[(oc * s.in_ch + ic) * t_n + t] as f64;
                for r in rs {
                    for k in 0..r.len {
                        out[r.o + k] += wv * xp[r.i + k * step] as f64;
                    }
                }
            }
        }
    });
    y
}

/// dL/dx for `L = sum(dy * conv(x, w))`.
pub fn backward_data(s: &ConvSpec, n: usize, ie: [usize; 3], dy: &[f32], w: &[f32]) -> Vec<f64> {
    let oe = s.out_dims(ie).expect("kernel fits");
    let (pi, po, t_n) = (
        ie.iter().product::<usize>(),
        oe.iter().product::<usize>(),
        s.taps(),
    );
    let all: Vec<Vec<Run>> = (0..t_n).map(|t| runs(s, t, ie, oe)).collect();
    let mut dx = vec![0.0f64; n * s.in_ch * pi];
    let step = s.stride[2];
    dx.par_chunks_mut(pi).enumerate().for_each(|(nc, g)| {
        let (bn, ic) = (nc / s.in_ch, nc % s.in_ch);
        for oc in 0..s.out_ch {
            let gp = &dy[(bn * s.out_ch + oc) * po..][..po];
            for (t, rs) in all.iter().enumerate() {
                let wv = w[(oc * s.in_ch + ic) * t_n + t] as f64;
                for r in rs {
                    for k in 0..r.len {
                        g[r.i + k * step] += wv * gp[r.o + k] as f64;
                    }
                }
            }
        }
    });
    dx
}

/// (dL/dw, dL/db) for `L = sum(dy * conv(x, w) + b)`.
pub fn backward_weight(
    s: &ConvSpec,
    n: usize,
    ie: [usize; 3],
    x: &[f32],
    dy: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    let oe = s.out_dims(ie).expect("kernel fits");
    let (pi, po, t_n) = (
        ie.iter().product::<usize>(),
        oe.iter().product::<usize>(),
        s.taps(),
    );
    let all: Vec<Vec<Run>> = (0..t_n).map(|t| runs(s, t, ie, oe)).collect();
    let step = s.stride[2];
    let mut dw = vec![0.0f64; s.out_ch * s.in_ch * t_n];
    dw.par_chunks_mut(t_n).enumerate().for_each(|(oi, g)| {
        let (oc, ic) = (oi / s.in_ch, oi % s.in_ch);
        for bn in 0..n {
            let xp = &x[(bn * s.in_ch + ic) * pi..][..pi];
            let gp = &dy[(bn * s.out_ch + oc) * po..][..po];
            for (t, rs) in all.iter().enumerate() {
                let mut acc = 0.0;
                for r in rs {
                    for k in 0..r.len {
                        acc += gp[r.o + k] as f64 * xp[r.i + k * step] as f64;
                    }
                }
                g[t] += acc;
            }
        }
    });
    let db = (0..s.out_ch)
        .map(|oc| {
            (0..n)
                .map(|bn| {
                    dy[(bn * s.out_ch + oc) * po..][..po]
                        .iter()
                        .map(|&v| v as f64)
                        .sum::<f64>()
                })
                .sum()
        })
        .collect();
    (dw, db)
}
