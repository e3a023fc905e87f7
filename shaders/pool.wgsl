// Pooling and resampling of NCDHW tensors (2-D is D = 1) (host side: src/nn/pool.rs, f64
// reference: src/nn/pool_cpu.rs). The row passes run on a grid: x along the row (W), y the row
// (z * H + y), z the (batch item, channel): no invocation divides to find its place (llvmpipe
// divides lane by lane). The gather passes (one invocation per input element over the windows
// holding it) serve the windows that do not tile the input.
//
//   max_forward / max_backward  window max (padding never wins); arg stores the flat input
//                               position of the max as f32 (exact below 2^24)
//   avg_forward / avg_backward  window mean, padding counted (PyTorch's count_include_pad)
//   up_forward / up_backward    nearest up-sampling by integer factors (backward sums blocks)
//   view_max_forward / _backward  MVCNN view pooling: max over V views of rows (n*V + v);
//                               the gradient goes to the arg-max view

struct Params {
    count: u32,
    c: u32,
    views: u32,
    plane: u32, // view pooling: elements per view row
    id: u32,
    ih: u32,
    iw: u32,
    n: u32,
    od: u32,
    oh: u32,
    ow: u32,
    _p0: u32,
    kd: u32,
    kh: u32,
    kw: u32,
    _p1: u32,
    sd: u32,
    sh: u32,
    sw: u32,
    _p2: u32,
    pd: u32,
    ph: u32,
    pw: u32,
    _p3: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<storage, read_write> arg: array<f32>;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

struct Window {
    best: f32,
    at: u32,
    sum: f32,
}

// The window of output (nc, oz, oy, ox).
fn window_reduce(nc: u32, oz: u32, oy: u32, ox: u32) -> Window {
    let pi = p.id * p.ih * p.iw;
    var best = -3.4e38;
    var at = 0u;
    var s = 0.0;
    for (var kz = 0u; kz < p.kd; kz++) {
        let iz = i32(oz * p.sd + kz) - i32(p.pd);
        for (var ky = 0u; ky < p.kh; ky++) {
            let iy = i32(oy * p.sh + ky) - i32(p.ph);
            for (var kx = 0u; kx < p.kw; kx++) {
                let ix = i32(ox * p.sw + kx) - i32(p.pw);
                if iz < 0 || iz >= i32(p.id) || iy < 0 || iy >= i32(p.ih) || ix < 0 || ix >= i32(p.iw) {
                    continue;
                }
                let q = (u32(iz) * p.ih + u32(iy)) * p.iw + u32(ix);
                let v = a[nc * pi + q];
                s += v;
                if v > best {
                    best = v;
                    at = q;
                }
            }
        }
    }
    return Window(best, at, s);
}

// The output row of this workgroup (grid: x = ox, y = oz * oh + oy, z = nc); false past it.
struct Out {
    nc: u32,
    oz: u32,
    oy: u32,
    ox: u32,
    i: u32,
}

fn out_at(gid: vec3<u32>, wg: vec3<u32>) -> Out {
    let oy = wg.y % p.oh;
    let oz = wg.y / p.oh;
    return Out(wg.z, oz, oy, gid.x, ((wg.z * p.od + oz) * p.oh + oy) * p.ow + gid.x);
}

@compute @workgroup_size(64)
fn max_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.ow {
        return;
    }
    let o = out_at(gid, wg);
    let r = window_reduce(o.nc, o.oz, o.oy, o.ox);
    y[o.i] = r.best;
    arg[o.i] = f32(r.at);
}

@compute @workgroup_size(64)
fn avg_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.ow {
        return;
    }
    let o = out_at(gid, wg);
    y[o.i] = window_reduce(o.nc, o.oz, o.oy, o.ox).sum / f32(p.kd * p.kh * p.kw);
}

// Windows that tile the input (stride = kernel, no padding, input = output x stride): each
// output writes its window of dx, the gradient at the max and 0 elsewhere. a = dy, b = arg.
@compute @workgroup_size(64)
fn max_backward_tiled(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.ow {
        return;
    }
    let o = out_at(gid, wg);
    let g = a[o.i];
    let at = u32(b[o.i]);
    let base = o.nc * p.id * p.ih * p.iw;
    for (var kz = 0u; kz < p.kd; kz++) {
        for (var ky = 0u; ky < p.kh; ky++) {
            let row = ((o.oz * p.kd + kz) * p.ih + o.oy * p.kh + ky) * p.iw + o.ox * p.kw;
            for (var kx = 0u; kx < p.kw; kx++) {
                y[base + row + kx] = select(0.0, g, row + kx == at);
            }
        }
    }
}

// a = dy, b = arg (max) ; y = dx. count = input elements.
fn window_gather(i: u32, is_max: bool) {
    let po = p.od * p.oh * p.ow;
    let pi = p.id * p.ih * p.iw;
    let q = i % pi;
    let nc = i / pi;
    let qx = i32(q % p.iw);
    let qy = i32((q / p.iw) % p.ih);
    let qz = i32(q / (p.iw * p.ih));
    var s = 0.0;
    if p.kd == p.sd && p.kh == p.sh && p.kw == p.sw && p.pd + p.ph + p.pw == 0u {
        // windows that tile the input (a global pool): the one window holding q, if any
        let oz = u32(qz) / p.sd;
        let oy = u32(qy) / p.sh;
        let ox = u32(qx) / p.sw;
        if oz < p.od && oy < p.oh && ox < p.ow {
            let j = nc * po + (oz * p.oh + oy) * p.ow + ox;
            if !is_max || u32(b[j]) == q {
                s = a[j];
            }
        }
    } else {
        s = window_sum(q, nc, qz, qy, qx, is_max);
    }
    if is_max {
        y[i] = s;
    } else {
        y[i] = s / f32(p.kd * p.kh * p.kw);
    }
}

// The sum of a over the windows that hold input position q (at qz, qy, qx) of plane nc (is_max:
// only those whose arg b is q).
fn window_sum(q: u32, nc: u32, qz: i32, qy: i32, qx: i32, is_max: bool) -> f32 {
    let po = p.od * p.oh * p.ow;
    var s = 0.0;
    for (var kz = 0u; kz < p.kd; kz++) {
        let nz = qz + i32(p.pd) - i32(kz);
        if nz < 0 || nz % i32(p.sd) != 0 || nz / i32(p.sd) >= i32(p.od) {
            continue;
        }
        for (var ky = 0u; ky < p.kh; ky++) {
            let ny = qy + i32(p.ph) - i32(ky);
            if ny < 0 || ny % i32(p.sh) != 0 || ny / i32(p.sh) >= i32(p.oh) {
                continue;
            }
            for (var kx = 0u; kx < p.kw; kx++) {
                let nx = qx + i32(p.pw) - i32(kx);
                if nx < 0 || nx % i32(p.sw) != 0 || nx / i32(p.sw) >= i32(p.ow) {
                    continue;
                }
                let o = (u32(nz / i32(p.sd)) * p.oh + u32(ny / i32(p.sh))) * p.ow + u32(nx / i32(p.sw));
                let j = nc * po + o;
                if is_max {
                    if u32(b[j]) == q {
                        s += a[j];
                    }
                } else {
                    s += a[j];
                }
            }
        }
    }
    return s;
}

@compute @workgroup_size(64)
fn max_backward_gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i < p.count {
        window_gather(i, true);
    }
}

@compute @workgroup_size(64)
fn avg_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i < p.count {
        window_gather(i, false);
    }
}

// Nearest up-sampling by factors (kd, kh, kw), per input element (grid: x = ix, y = a block
// of UP_ROWS rows iz * ih + iy, z = nc): forward writes its block of outputs, backward sums
// it. A workgroup takes UP_ROWS rows: one row each left coarse levels (40 columns wide)
// paying llvmpipe's cost per workgroup more than their work. Per output element instead,
// lanes reading their inputs, was slower (the reads become gathers; docs/benchmarks.md).
const UP_ROWS: u32 = 8u;

@compute @workgroup_size(64)
fn up_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.iw {
        return;
    }
    let obase = wg.z * p.od * p.oh * p.ow;
    for (var r = 0u; r < UP_ROWS; r++) {
        let rowi = wg.y * UP_ROWS + r;
        if rowi >= p.id * p.ih {
            return;
        }
        let iy = rowi % p.ih;
        let iz = rowi / p.ih;
        let v = a[((wg.z * p.id + iz) * p.ih + iy) * p.iw + gid.x];
        for (var dz = 0u; dz < p.kd; dz++) {
            for (var dy = 0u; dy < p.kh; dy++) {
                let row = obase + ((iz * p.kd + dz) * p.oh + iy * p.kh + dy) * p.ow + gid.x * p.kw;
                for (var dx = 0u; dx < p.kw; dx++) {
                    y[row + dx] = v;
                }
            }
        }
    }
}

// a = dy here (the output's extent in (od, oh, ow)); y = dx at the input
@compute @workgroup_size(64)
fn up_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.iw {
        return;
    }
    let obase = wg.z * p.od * p.oh * p.ow;
    for (var r = 0u; r < UP_ROWS; r++) {
        let rowi = wg.y * UP_ROWS + r;
        if rowi >= p.id * p.ih {
            return;
        }
        let iy = rowi % p.ih;
        let iz = rowi / p.ih;
        let i = ((wg.z * p.id + iz) * p.ih + iy) * p.iw + gid.x;
        var s = 0.0;
        for (var dz = 0u; dz < p.kd; dz++) {
            for (var dy = 0u; dy < p.kh; dy++) {
                let row = obase + ((iz * p.kd + dz) * p.oh + iy * p.kh + dy) * p.ow + gid.x * p.kw;
                for (var dx = 0u; dx < p.kw; dx++) {
                    s += a[row + dx];
                }
            }
        }
        y[i] = s;
    }
}

// i over outputs (n, e); a = x with rows n*V + v of `plane` elements
@compute @workgroup_size(64)
fn view_max_forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let e = i % p.plane;
    let n = i / p.plane;
    var best = a[(n * p.views) * p.plane + e];
    var at = 0u;
    for (var v = 1u; v < p.views; v++) {
        let x = a[(n * p.views + v) * p.plane + e];
        if x > best {
            best = x;
            at = v;
        }
    }
    y[i] = best;
    arg[i] = f32(at);
}

// i over inputs; a = dy, b = arg
@compute @workgroup_size(64)
fn view_max_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let e = i % p.plane;
    let v = (i / p.plane) % p.views;
    let n = i / (p.plane * p.views);
    let j = n * p.plane + e;
    y[i] = select(0.0, a[j], u32(b[j]) == v);
}
