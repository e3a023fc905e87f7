// Batch normalisation over (N, spatial) per channel (host side: src/nn/batchnorm.rs, f64
// reference: src/nn/batchnorm_cpu.rs). Sums come from reduce.wgsl.
//
//   stats     per channel: mean, 1/sqrt(var + eps) from sum x and sum x^2 over m elements
//             (biased variance); training also moves the running mean / unbiased variance
//   normalize y = gamma (x - mean) invstd + beta, stats = (mean[C], invstd[C])
//   backward  dx = gamma invstd (dy - sum(dy)/m - xhat sum(dy xhat)/m)   (training)
//             dx = gamma invstd dy                                      (inference)
//   params    dgamma += sum(dy xhat) (out), dbeta += sum(dy) (binding 6)

struct Params {
    count: u32,
    c: u32,
    plane: u32,
    m: f32,
    eps: f32,
    momentum: f32,
    training: u32,
    _p: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> sums: array<f32>;    // stats: (sum x, sum x^2); backward: (sum dy, sum dy x)
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<storage, read_write> running: array<f32>; // (mean[C], var[C])
@group(0) @binding(7) var<storage, read> dy: array<f32>;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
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
        mean = sums[c] / p.m;
        var_ = max(sums[p.c + c] / p.m - mean * mean, 0.0);
        let unbiased = var_ * p.m / max(p.m - 1.0, 1.0);
        running[c] = (1.0 - p.momentum) * running[c] + p.momentum * mean;
        running[p.c + c] = (1.0 - p.momentum) * running[p.c + c] + p.momentum * unbiased;
    }
    out[c] = mean;
    out[p.c + c] = 1.0 / sqrt(var_ + p.eps);
}

// sums = stats here
@compute @workgroup_size(64)
fn normalize(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let c = (i / p.plane) % p.c;
    out[i] = gamma[c] * (x[i] - sums[c]) * sums[p.c + c] + beta[c];
}

// beta = stats (mean, invstd) here; sums = (sum dy, sum dy x)
@compute @workgroup_size(64)
fn backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= p.count {
        return;
    }
    let c = (i / p.plane) % p.c;
    let mean = beta[c];
    let invstd = beta[p.c + c];
    var g = dy[i];
    if p.training != 0u {
        let sdy = sums[c];
        let sdyxhat = invstd * (sums[p.c + c] - mean * sdy);
        let xhat = (x[i] - mean) * invstd;
        g = g - sdy / p.m - xhat * sdyxhat / p.m;
    }
    out[i] = gamma[c] * invstd * g;
}

// out = dgamma, running = dbeta (both accumulated); beta = stats; sums = (sum dy, sum dy x)
@compute @workgroup_size(64)
fn params(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= p.c {
        return;
    }
    let mean = beta[c];
    let invstd = beta[p.c + c];
    out[c] += invstd * (sums[p.c + c] - mean * sums[c]);
    running[c] += sums[c];
}
