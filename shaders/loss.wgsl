// Losses (host side: src/nn/loss.rs, f64 reference: src/nn/loss_cpu.rs). Per-position terms here,
// totals through reduce.wgsl, gradients scaled by the totals read from a small tensor so
// nothing returns to the host.
//
//   ce_terms     logits z (N, C, P), labels t (N, P) as f32, class weights w (C):
//                loss[n,p] = w[t] (logsumexp(z) - z[t]), weight[n,p] = w[t]; 0 for the ignore label
//   ce_backward  dz = (softmax(z) - onehot(t)) w[t] / W   (W = sum of weights, totals[1])
//   point_terms     f(a - b) m with m (N, 1 or C, P) broadcast over channels, mask term m;
//                   f: 0 = |d| (L1), 1 = d^2 (MSE), 2 = smooth L1 (d^2 / (2 beta) below beta,
//                   |d| - beta / 2 above)
//   point_backward  da = f'(a - b) m / M   (M = sum of mask terms, totals[1])
//   tv_terms        |x[y, x+1] - x[y, x]| m[y, x] + |x[y+1, x] - x[y, x]| m[y, x] for (N, C, H, W)
//                   with m (N, 1, H, W) (pairs leaving the image count 0); term m per channel
//   tv_backward     dx = the sign terms of every pair x takes part in, / M
//   ratio           out[0] = totals[0] / totals[1] (0 when totals[1] is 0)

struct Params {
    count: u32,
    c: u32,
    plane: u32,
    ignore: u32,
    mask_channels: u32,
    op: u32,
    beta: f32,
    width: u32, // tv: W (plane = H W)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> z: array<f32>;
@group(0) @binding(2) var<storage, read> t: array<f32>;
@group(0) @binding(3) var<storage, read> w: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;  // loss terms or gradient
@group(0) @binding(5) var<storage, read> totals: array<f32>;      // (loss sum, weight sum)
@group(0) @binding(6) var<storage, read_write> out2: array<f32>; // normaliser terms

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

// count = N * P positions
@compute @workgroup_size(64)
fn ce_terms(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let n = i / p.plane;
    let q = i % p.plane;
    let label = u32(t[i]);
    if label == p.ignore || label >= p.c {
        out[i] = 0.0;
        out2[i] = 0.0;
        return;
    }
    let base = n * p.c * p.plane + q;
    var mx = -3.4e38;
    for (var c = 0u; c < p.c; c++) {
        mx = max(mx, z[base + c * p.plane]);
    }
    var s = 0.0;
    for (var c = 0u; c < p.c; c++) {
        s += exp(z[base + c * p.plane] - mx);
    }
    let lse = log(s) + mx;
    out[i] = w[label] * (lse - z[base + label * p.plane]);
    out2[i] = w[label];
}

// count = N * P positions; out = dz (N, C, P)
@compute @workgroup_size(64)
fn ce_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let n = i / p.plane;
    let q = i % p.plane;
    let label = u32(t[i]);
    let base = n * p.c * p.plane + q;
    if label == p.ignore || label >= p.c || totals[1] <= 0.0 {
        for (var c = 0u; c < p.c; c++) {
            out[base + c * p.plane] = 0.0;
        }
        return;
    }
    var mx = -3.4e38;
    for (var c = 0u; c < p.c; c++) {
        mx = max(mx, z[base + c * p.plane]);
    }
    var s = 0.0;
    for (var c = 0u; c < p.c; c++) {
        s += exp(z[base + c * p.plane] - mx);
    }
    let k = w[label] / totals[1];
    for (var c = 0u; c < p.c; c++) {
        let sm = exp(z[base + c * p.plane] - mx) / s;
        out[base + c * p.plane] = k * (sm - select(0.0, 1.0, c == label));
    }
}

fn mask_at(i: u32) -> f32 {
    let q = i % p.plane;
    let c = (i / p.plane) % p.c;
    let n = i / (p.plane * p.c);
    return w[(n * p.mask_channels + c % p.mask_channels) * p.plane + q];
}

// z = a, t = b, w = mask; count = elements
@compute @workgroup_size(64)
fn point_terms(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let m = mask_at(i);
    let d = z[i] - t[i];
    var f = abs(d);
    if p.op == 1u {
        f = d * d;
    } else if p.op == 2u {
        f = select(abs(d) - 0.5 * p.beta, 0.5 * d * d / p.beta, abs(d) < p.beta);
    }
    out[i] = f * m;
    out2[i] = m;
}

@compute @workgroup_size(64)
fn point_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let d = z[i] - t[i];
    var s = 0.0;
    if d > 0.0 {
        s = 1.0;
    } else if d < 0.0 {
        s = -1.0;
    }
    if p.op == 1u {
        s = 2.0 * d;
    } else if p.op == 2u && abs(d) < p.beta {
        s = d / p.beta;
    }
    out[i] = select(0.0, s * mask_at(i) / totals[1], totals[1] > 0.0);
}

fn sgn(d: f32) -> f32 {
    return select(select(0.0, -1.0, d < 0.0), 1.0, d > 0.0);
}

// z = x (N, C, H, W), w = mask (N, 1, H, W); count = elements
@compute @workgroup_size(64)
fn tv_terms(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let q = i % p.plane;
    let n = i / (p.plane * p.c);
    let xx = q % p.width;
    let m = w[n * p.plane + q];
    var f = 0.0;
    if xx + 1u < p.width {
        f += abs(z[i + 1u] - z[i]);
    }
    if q + p.width < p.plane {
        f += abs(z[i + p.width] - z[i]);
    }
    out[i] = f * m;
    out2[i] = m;
}

@compute @workgroup_size(64)
fn tv_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let q = i % p.plane;
    let n = i / (p.plane * p.c);
    let xx = q % p.width;
    let mb = n * p.plane;
    var g = 0.0;
    let m = w[mb + q];
    if xx + 1u < p.width {
        g -= sgn(z[i + 1u] - z[i]) * m;
    }
    if q + p.width < p.plane {
        g -= sgn(z[i + p.width] - z[i]) * m;
    }
    if xx > 0u {
        g += sgn(z[i] - z[i - 1u]) * w[mb + q - 1u];
    }
    if q >= p.width {
        g += sgn(z[i] - z[i - p.width]) * w[mb + q - p.width];
    }
    out[i] = select(0.0, g / totals[1], totals[1] > 0.0);
}

@compute @workgroup_size(1)
fn ratio() {
    out[0] = select(0.0, totals[0] / totals[1], totals[1] > 0.0);
}
