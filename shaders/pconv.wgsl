// Partial convolution 2-D (NVIDIA, Liu et al. 2018) around conv.wgsl (host side:
// src/nn/pconv.rs, f64 reference: src/nn/pconv_cpu.rs). With a one-channel mask M (N, 1, H, W)
// broadcast over the input channels:
//   out = (W . (X * M)) * sum(1) / sum(M) + b  where the window holds a valid pixel, else 0,
//   new mask = 1 there, else 0;  sum(1) / sum(M) = taps / (mask sum over the window).
//
//   mask_update  per output position: ratio and new mask (grid: x = ox, y = oy, z = n)
//   finish       y = (raw * ratio + b) * new_mask   (grid: x = positions, y = channel, z = n)
//   grad_raw     draw = dy * ratio * new_mask  (the conv backward passes take it from there)

struct Params {
    n: u32,
    c: u32,
    ih: u32,
    iw: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    kw: u32,
    sh: u32,
    sw: u32,
    ph: u32,
    pw: u32,
    dh: u32,
    dw: u32,
    has_bias: u32,
    _p: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;      // mask (update) / raw or dy
@group(0) @binding(2) var<storage, read> ratio: array<f32>;  // (N, 1, Ho, Wo)
@group(0) @binding(3) var<storage, read> valid: array<f32>;  // new mask (N, 1, Ho, Wo)
@group(0) @binding(4) var<storage, read> bias: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<storage, read_write> out2: array<f32>;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

// a = mask; out = ratio, out2 = new mask
@compute @workgroup_size(64)
fn mask_update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    let ox = gid.x;
    if ox >= p.ow {
        return;
    }
    let oy = wg.y;
    let n = wg.z;
    var s = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let iy = i32(oy * p.sh + ky * p.dh) - i32(p.ph);
        for (var kx = 0u; kx < p.kw; kx++) {
            let ix = i32(ox * p.sw + kx * p.dw) - i32(p.pw);
            if iy >= 0 && iy < i32(p.ih) && ix >= 0 && ix < i32(p.iw) {
                s += a[(n * p.ih + u32(iy)) * p.iw + u32(ix)];
            }
        }
    }
    let ok = s > 0.0;
    let i = (n * p.oh + oy) * p.ow + ox;
    out[i] = select(0.0, f32(p.kh * p.kw) / s, ok);
    out2[i] = select(0.0, 1.0, ok);
}

// a = raw (N, C, Ho, Wo); out = y
@compute @workgroup_size(64)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let po = p.oh * p.ow;
    let c = wg.y;
    let base = (wg.z * p.c + c) * po;
    let mbase = wg.z * po;
    var b = 0.0;
    if p.has_bias != 0u {
        b = bias[c];
    }
    for (var o = gid.x; o < po; o += nw.x * 64u) {
        out[base + o] = (a[base + o] * ratio[mbase + o] + b) * valid[mbase + o];
    }
}

// a = dy; out = draw
@compute @workgroup_size(64)
fn grad_raw(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let po = p.oh * p.ow;
    let base = (wg.z * p.c + wg.y) * po;
    let mbase = wg.z * po;
    for (var o = gid.x; o < po; o += nw.x * 64u) {
        out[base + o] = a[base + o] * ratio[mbase + o] * valid[mbase + o];
    }
}
