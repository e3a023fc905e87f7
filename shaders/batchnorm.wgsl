// Batch normalisation over (N, spatial) per channel, training and inference, with an optional
// activation fused in (host side: src/nn/batchnorm.rs, f64 reference: src/nn/batchnorm_cpu.rs
// composed with src/nn/elementwise_cpu.rs).
//
//   moments       per (chunk of the plane, channel): partial sums of x and x^2 over the batch
//   stats         per channel: mean, 1/sqrt(var + eps) from the partials over m elements
//                 (biased variance); training also moves the running mean / unbiased variance;
//                 inference takes the running statistics
//   normalize     y = f(a x + b), a = gamma invstd, b = beta - a mean, f = identity (0),
//                 ReLU (1) or LeakyReLU(alpha) (2)
//   grad_moments  partial sums of g and g x, g = dy f'(a x + b)
//   grad_stats    per channel: (sum g, sum g x) from the partials
//   backward      dx = a (g - sum(g)/m - xhat sum(g xhat)/m) (training), a g (inference)
//   params        dgamma += sum(g xhat), dbeta += sum(g)
//
// The per-element passes run on a grid (x: positions, y: channel, z: batch item) and walk the
// plane in strides of the grid's width, so no invocation divides to find its channel.

struct Params {
    n: u32,
    c: u32,
    plane: u32,
    m: f32,
    eps: f32,
    momentum: f32,
    training: u32,
    act: u32,
    alpha: f32,
    chunk: u32,
    chunks: u32,
    _p: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> stats_in: array<f32>;  // (mean[C], invstd[C])
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<storage, read_write> running: array<f32>; // (mean[C], var[C])
@group(0) @binding(7) var<storage, read> dy: array<f32>;
@group(0) @binding(8) var<storage, read_write> part: array<f32>;   // (2, C, chunks)
@group(0) @binding(9) var<storage, read> gsums: array<f32>;       // (sum g[C], sum g x[C])
@group(0) @binding(10) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(11) var<storage, read_write> dbeta: array<f32>;

fn plane_base(wg: vec3<u32>) -> u32 {
    return (wg.z * p.c + wg.y) * p.plane;
}

// the affine map (a, b) of channel c
fn affine(c: u32) -> vec2<f32> {
    let a = gamma[c] * stats_in[p.c + c];
    return vec2<f32>(a, beta[c] - a * stats_in[c]);
}

fn act(v: f32) -> f32 {
    if p.act == 1u {
        return max(v, 0.0);
    } else if p.act == 2u {
        return select(p.alpha * v, v, v > 0.0);
    }
    return v;
}

fn act_slope(v: f32) -> f32 {
    if p.act == 1u {
        return select(0.0, 1.0, v > 0.0);
    } else if p.act == 2u {
        return select(p.alpha, 1.0, v > 0.0);
    }
    return 1.0;
}

// gid.x = chunk, gid.y = channel
@compute @workgroup_size(64)
fn moments(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    let c = gid.y;
    if k >= p.chunks {
        return;
    }
    let lo = k * p.chunk;
    let hi = min(p.plane, lo + p.chunk);
    var s1 = 0.0;
    var s2 = 0.0;
    for (var n = 0u; n < p.n; n++) {
        let base = (n * p.c + c) * p.plane;
        for (var q = lo; q < hi; q++) {
            let v = x[base + q];
            s1 += v;
            s2 += v * v;
        }
    }
    part[c * p.chunks + k] = s1;
    part[(p.c + c) * p.chunks + k] = s2;
}

fn part_sum(r: u32) -> f32 {
    var s = 0.0;
    for (var k = 0u; k < p.chunks; k++) {
        s += part[r * p.chunks + k];
    }
    return s;
}

// out = stats (mean[C], invstd[C])
@compute @workgroup_size(64)
fn stats(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= p.c {
        return;
    }
    var mean = running[c];
    var var_ = running[p.c + c];
    if p.training != 0u {
        mean = part_sum(c) / p.m;
        var_ = max(part_sum(p.c + c) / p.m - mean * mean, 0.0);
        let unbiased = var_ * p.m / max(p.m - 1.0, 1.0);
        running[c] = (1.0 - p.momentum) * running[c] + p.momentum * mean;
        running[p.c + c] = (1.0 - p.momentum) * running[p.c + c] + p.momentum * unbiased;
    }
    out[c] = mean;
    out[p.c + c] = 1.0 / sqrt(var_ + p.eps);
}

@compute @workgroup_size(64)
fn normalize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let ab = affine(wg.y);
    let base = plane_base(wg);
    for (var q = gid.x; q < p.plane; q += nw.x * 64u) {
        out[base + q] = act(ab.x * x[base + q] + ab.y);
    }
}

// gid.x = chunk, gid.y = channel
@compute @workgroup_size(64)
fn grad_moments(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    let c = gid.y;
    if k >= p.chunks {
        return;
    }
    let ab = affine(c);
    let lo = k * p.chunk;
    let hi = min(p.plane, lo + p.chunk);
    var s1 = 0.0;
    var s2 = 0.0;
    for (var n = 0u; n < p.n; n++) {
        let base = (n * p.c + c) * p.plane;
        for (var q = lo; q < hi; q++) {
            let v = x[base + q];
            let g = dy[base + q] * act_slope(ab.x * v + ab.y);
            s1 += g;
            s2 += g * v;
        }
    }
    part[c * p.chunks + k] = s1;
    part[(p.c + c) * p.chunks + k] = s2;
}

// out = (sum g[C], sum g x[C])
@compute @workgroup_size(64)
fn grad_stats(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= p.c {
        return;
    }
    out[c] = part_sum(c);
    out[p.c + c] = part_sum(p.c + c);
}

@compute @workgroup_size(64)
fn backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let c = wg.y;
    let base = plane_base(wg);
    let ab = affine(c);
    let mean = stats_in[c];
    let invstd = stats_in[p.c + c];
    let k = ab.x;
    // dx = k (g - sg/m - xhat sgxhat/m), xhat = (x - mean) invstd: dx = k g + u x + v
    var u = 0.0;
    var v = 0.0;
    if p.training != 0u {
        let sg = gsums[c];
        let sgxhat = invstd * (gsums[p.c + c] - mean * sg);
        u = -k * invstd * sgxhat / p.m;
        v = -k * sg / p.m - u * mean;
    }
    for (var q = gid.x; q < p.plane; q += nw.x * 64u) {
        let xv = x[base + q];
        let g = dy[base + q] * act_slope(ab.x * xv + ab.y);
        out[base + q] = k * g + u * xv + v;
    }
}

@compute @workgroup_size(64)
fn params(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= p.c {
        return;
    }
    let mean = stats_in[c];
    let invstd = stats_in[p.c + c];
    dgamma[c] += invstd * (gsums[p.c + c] - mean * gsums[c]);
    dbeta[c] += gsums[c];
}
