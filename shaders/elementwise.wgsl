// Element-wise layers and tensor arithmetic (host side: src/nn/elementwise.rs, f64 reference:
// src/nn/elementwise_cpu.rs). One invocation per element; index = x + y * 65535 * 64.
//
//   act_forward   y = f(x) for ReLU (0), LeakyReLU(alpha) (1), sigmoid (2), tanh (3)
//   act_backward  dx = dy * f'(.) from x (ReLU, LeakyReLU) or from y (sigmoid, tanh)
//   mul_mask      y[n,c,p] = x[n,c,p] * m[n, c % mc, p]   (masks of 1 or C channels; for
//                 2-D (N, C) tensors the plane is 1)
//   axpy          y += alpha * x
//   scale         y *= alpha
//   fill          y = alpha
//   fill_scaled   y = alpha * b[0]   (a one-element tensor spread over y)
//   masked_fill   y = a where b == 0, alpha where b != 0 (b broadcast like mul_mask's masks)
//   masked_keep   y = a where b == 0, 0 where b != 0      (its gradient)

struct Params {
    count: u32,
    op: u32,
    alpha: f32,
    plane: u32, // mul_mask: positions per channel
    channels: u32,
    mask_channels: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

@compute @workgroup_size(64)
fn act_forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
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

// a = x (ReLU, LeakyReLU) or y (sigmoid, tanh), b = dy
@compute @workgroup_size(64)
fn act_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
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

@compute @workgroup_size(64)
fn mul_mask(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let q = i % p.plane;
    let c = (i / p.plane) % p.channels;
    let n = i / (p.plane * p.channels);
    y[i] = a[i] * b[(n * p.mask_channels + c % p.mask_channels) * p.plane + q];
}

@compute @workgroup_size(64)
fn axpy(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] += p.alpha * a[i];
}

@compute @workgroup_size(64)
fn scale(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] *= p.alpha;
}

@compute @workgroup_size(64)
fn fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] = p.alpha;
}

@compute @workgroup_size(64)
fn fill_scaled(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] = p.alpha * b[0];
}

fn mask_value(i: u32) -> f32 {
    let q = i % p.plane;
    let c = (i / p.plane) % p.channels;
    let n = i / (p.plane * p.channels);
    return b[(n * p.mask_channels + c % p.mask_channels) * p.plane + q];
}

@compute @workgroup_size(64)
fn masked_fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] = select(a[i], p.alpha, mask_value(i) != 0.0);
}

@compute @workgroup_size(64)
fn masked_keep(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    y[i] = select(a[i], 0.0, mask_value(i) != 0.0);
}
