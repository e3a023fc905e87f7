//! Float64 reference of bilinear grid sampling ([`grid_sample`](super::grid_sample)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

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
pub fn forward(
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
pub fn backward(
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
