// Element-wise layers and tensor arithmetic (host side: src/nn/elementwise.rs, f64 reference:
// src/nn/elementwise_cpu.rs). One invocation per element; index = x + y * 65535 * 64.
//
//   act_forward   y = f(x) for ReLU (0), LeakyReLU(alpha) (1), sigmoid (2), tanh (3)
//   act_backward  dx = dy * f'(.) from x (ReLU, LeakyReLU) or from y (sigmoid, tanh)
//   masked        with a mask m[n, c % mc, p] of 1 or C channels (2-D (N, C) tensors have a
//                 plane of 1): x m (op 0), alpha where m != 0 (op 1), 0 where m != 0 (op 2);
//                 masked4 the same over planes of a multiple of 4 values
//   maximum       y = max(a, b)
//   axpy          y += alpha * x
//   scale         y *= alpha
//   fill          y = alpha
//   fill_scaled   y = alpha * b[0]   (a one-element tensor spread over y)

struct Params {
    count: u32,
    op: u32,
    alpha: f32,
    plane: u32, // the mask passes: positions per channel
    channels: u32,
    mask_channels: u32,
    batch: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

// Elements per invocation, lane-contiguous (element = group's first + r * 64 + lane):
// llvmpipe pays about a microsecond per workgroup, as much as a few thousand elements cost.
const EPI: u32 = 16u;

fn index(wid: vec3<u32>, lid: u32, r: u32) -> u32 {
    return (wid.x + wid.y * 65535u) * 64u * EPI + r * 64u + lid;
}

@compute @workgroup_size(64)
fn act_forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        let x = a[i];
        var v = x;
        switch p.op {
            case 0u: { v = max(x, 0.0); }
            case 1u: { v = select(p.alpha * x, x, x > 0.0); }
            case 2u: { v = 1.0 / (1.0 + exp(-x)); }
            case 3u: { v = tanh(x); }
            default: {}
        }
        y[i] = v;
    }
}

// a = x (ReLU, LeakyReLU) or y (sigmoid, tanh), b = dy
@compute @workgroup_size(64)
fn act_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        let s = a[i];
        var d = 1.0;
        switch p.op {
            case 0u: { d = select(0.0, 1.0, s > 0.0); }
            case 1u: { d = select(p.alpha, 1.0, s > 0.0); }
            case 2u: { d = s * (1.0 - s); }
            case 3u: { d = 1.0 - s * s; }
            default: {}
        }
        y[i] = b[i] * d;
    }
}

@compute @workgroup_size(64)
fn axpy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        y[i] += p.alpha * a[i];
    }
}

@compute @workgroup_size(64)
fn scale(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        y[i] *= p.alpha;
    }
}

@compute @workgroup_size(64)
fn fill(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        y[i] = p.alpha;
    }
}

@compute @workgroup_size(64)
fn fill_scaled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        y[i] = p.alpha * b[0];
    }
}

// The mask passes run on a grid (x: positions, y: channel, z: batch item), each invocation
// striding over the plane: mask m[n, c % mc, q] against x[n, c, q] with no index division.
// op: 0 multiply (mul_mask), 1 fill with alpha where m != 0 (masked_fill), 2 zero where
// m != 0 (masked_keep, the fill's gradient).
@compute @workgroup_size(64)
fn masked(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let c = wg.y;
    let base = (wg.z * p.channels + c) * p.plane;
    let mbase = (wg.z * p.mask_channels + c % p.mask_channels) * p.plane;
    for (var q = gid.x; q < p.plane; q += nw.x * 64u) {
        let m = b[mbase + q];
        let x = a[base + q];
        var v = x * m;
        if p.op == 1u {
            v = select(x, p.alpha, m != 0.0);
        } else if p.op == 2u {
            v = select(x, 0.0, m != 0.0);
        }
        y[base + q] = v;
    }
}

// masked over planes of a multiple of 4 values, as vec4: llvmpipe loads and stores a value
// that differs across lanes one lane at a time, and a vec4 costs about twice a scalar for four
// values.
@group(0) @binding(1) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y4: array<vec4<f32>>;

@compute @workgroup_size(64)
fn masked4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let c = wg.y;
    let plane4 = p.plane / 4u;
    let base = (wg.z * p.channels + c) * plane4;
    let mbase = (wg.z * p.mask_channels + c % p.mask_channels) * plane4;
    for (var q = gid.x; q < plane4; q += nw.x * 64u) {
        let m = b4[mbase + q];
        let x = a4[base + q];
        var v = x * m;
        if p.op == 1u {
            v = select(x, vec4<f32>(p.alpha), m != vec4<f32>(0.0));
        } else if p.op == 2u {
            v = select(x, vec4<f32>(0.0), m != vec4<f32>(0.0));
        }
        y4[base + q] = v;
    }
}

// y = max(a, b) elementwise (masks: either valid)
@compute @workgroup_size(64)
fn maximum(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = index(wid, lid, r);
        if i >= p.count {
            return;
        }
        y[i] = max(a[i], b[i]);
    }
}
