//! Float64 references of pooling, up-sampling and view pooling ([`pool`](super::pool)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

use super::pool::Window;

fn plane(e: [usize; 3]) -> usize {
    e.iter().product()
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
pub fn max_forward(x: &[f64], nc: usize, i: [usize; 3], w: &Window) -> (Vec<f64>, Vec<usize>) {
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

pub fn max_backward(dy: &[f64], arg: &[usize], nc: usize, i: [usize; 3], w: &Window) -> Vec<f64> {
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

pub fn avg_forward(x: &[f64], nc: usize, i: [usize; 3], w: &Window) -> Vec<f64> {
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

pub fn avg_backward(dy: &[f64], nc: usize, i: [usize; 3], w: &Window) -> Vec<f64> {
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

pub fn upsample_forward(x: &[f64], nc: usize, i: [usize; 3], f: [usize; 3]) -> Vec<f64> {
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
pub fn view_max_forward(x: &[f64], n: usize, views: usize) -> (Vec<f64>, Vec<usize>) {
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

/// Gradient of [`view_max_forward`] for (N, E) output gradients: (N*V, E).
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
