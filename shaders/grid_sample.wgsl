// Bilinear grid sampling (PyTorch's grid_sample, align_corners = false, zero padding) for
// appearance-flow inpainting (host side: src/nn/grid_sample.rs, f64 reference: src/nn/grid_sample_cpu.rs).
// x (N, C, H, W), grid (N, Ho, Wo, 2) of (gx, gy) in [-1, 1], y (N, C, Ho, Wo):
//   ix = ((gx + 1) W - 1) / 2,  iy = ((gy + 1) H - 1) / 2,  y = bilinear(x, ix, iy)
//
//   forward        one invocation per output element
//   backward_input dx += dy * corner weight, scattered with compare-exchange float adds
//   backward_grid  dgrid = sum_c dy * d(bilinear)/d(ix, iy) * (W/2, H/2), one per output position

struct Params {
    n: u32,
    c: u32,
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> grid: array<f32>;
@group(0) @binding(3) var<storage, read> dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<storage, read_write> dx: array<atomic<u32>>;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

struct Tap {
    x0: i32,
    y0: i32,
    fx: f32,
    fy: f32,
}

fn tap(n: u32, o: u32) -> Tap {
    let g = 2u * (n * p.ho * p.wo + o);
    let ix = ((grid[g] + 1.0) * f32(p.w) - 1.0) * 0.5;
    let iy = ((grid[g + 1u] + 1.0) * f32(p.h) - 1.0) * 0.5;
    let x0 = floor(ix);
    let y0 = floor(iy);
    return Tap(i32(x0), i32(y0), ix - x0, iy - y0);
}

fn texel(plane: u32, xx: i32, yy: i32) -> f32 {
    if xx < 0 || yy < 0 || xx >= i32(p.w) || yy >= i32(p.h) {
        return 0.0;
    }
    return x[plane + u32(yy) * p.w + u32(xx)];
}

@compute @workgroup_size(64)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    let po = p.ho * p.wo;
    if i >= p.n * p.c * po {
        return;
    }
    let o = i % po;
    let nc = i / po;
    let n = nc / p.c;
    let t = tap(n, o);
    let base = nc * p.h * p.w;
    let v00 = texel(base, t.x0, t.y0);
    let v10 = texel(base, t.x0 + 1, t.y0);
    let v01 = texel(base, t.x0, t.y0 + 1);
    let v11 = texel(base, t.x0 + 1, t.y0 + 1);
    y[i] = (v00 * (1.0 - t.fx) + v10 * t.fx) * (1.0 - t.fy) + (v01 * (1.0 - t.fx) + v11 * t.fx) * t.fy;
}

fn atomic_add(at: u32, v: f32) {
    var old = atomicLoad(&dx[at]);
    loop {
        let r = atomicCompareExchangeWeak(&dx[at], old, bitcast<u32>(bitcast<f32>(old) + v));
        if r.exchanged {
            break;
        }
        old = r.old_value;
    }
}

fn scatter(plane: u32, xx: i32, yy: i32, v: f32) {
    if xx < 0 || yy < 0 || xx >= i32(p.w) || yy >= i32(p.h) || v == 0.0 {
        return;
    }
    atomic_add(plane + u32(yy) * p.w + u32(xx), v);
}

@compute @workgroup_size(64)
fn backward_input(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    let po = p.ho * p.wo;
    if i >= p.n * p.c * po {
        return;
    }
    let o = i % po;
    let nc = i / po;
    let n = nc / p.c;
    let t = tap(n, o);
    let base = nc * p.h * p.w;
    let g = dy[i];
    scatter(base, t.x0, t.y0, g * (1.0 - t.fx) * (1.0 - t.fy));
    scatter(base, t.x0 + 1, t.y0, g * t.fx * (1.0 - t.fy));
    scatter(base, t.x0, t.y0 + 1, g * (1.0 - t.fx) * t.fy);
    scatter(base, t.x0 + 1, t.y0 + 1, g * t.fx * t.fy);
}

// y = dgrid (N, Ho, Wo, 2)
@compute @workgroup_size(64)
fn backward_grid(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    let po = p.ho * p.wo;
    if i >= p.n * po {
        return;
    }
    let o = i % po;
    let n = i / po;
    let t = tap(n, o);
    var gx = 0.0;
    var gy = 0.0;
    for (var c = 0u; c < p.c; c++) {
        let nc = n * p.c + c;
        let base = nc * p.h * p.w;
        let g = dy[nc * po + o];
        let v00 = texel(base, t.x0, t.y0);
        let v10 = texel(base, t.x0 + 1, t.y0);
        let v01 = texel(base, t.x0, t.y0 + 1);
        let v11 = texel(base, t.x0 + 1, t.y0 + 1);
        gx += g * ((v10 - v00) * (1.0 - t.fy) + (v11 - v01) * t.fy);
        gy += g * ((v01 - v00) * (1.0 - t.fx) + (v11 - v10) * t.fx);
    }
    y[2u * i] = gx * f32(p.w) * 0.5;
    y[2u * i + 1u] = gy * f32(p.h) * 0.5;
}
