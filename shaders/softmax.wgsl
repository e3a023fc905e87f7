// Softmax and log-softmax along one axis, forward and backward (host side: src/nn/softmax.rs,
// f64 reference: src/nn/softmax_cpu.rs). A tensor is viewed as (outer, axis, inner); one
// invocation per (outer, inner) row walks the axis (max-shifted, so large logits are safe).
//
//   softmax           y = exp(x - max) / sum exp(x - max)
//   log_softmax       y = x - max - log sum exp(x - max)
//   softmax_back      dx = y (dy - sum(dy y))              (a = y, b = dy)
//   log_softmax_back  dx = dy - exp(y) sum(dy)             (a = y, b = dy)

struct Params {
    rows: u32,  // outer * inner
    axis: u32,
    inner: u32,
    _p: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

fn row_start(r: u32) -> u32 {
    return (r / p.inner) * p.axis * p.inner + r % p.inner;
}

fn row_max(s: u32) -> f32 {
    var m = a[s];
    for (var k = 1u; k < p.axis; k++) {
        m = max(m, a[s + k * p.inner]);
    }
    return m;
}

fn row_sum_exp(s: u32, m: f32) -> f32 {
    var z = 0.0;
    for (var k = 0u; k < p.axis; k++) {
        z += exp(a[s + k * p.inner] - m);
    }
    return z;
}

@compute @workgroup_size(64)
fn softmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    let s = row_start(r);
    let m = row_max(s);
    let z = row_sum_exp(s, m);
    for (var k = 0u; k < p.axis; k++) {
        let i = s + k * p.inner;
        y[i] = exp(a[i] - m) / z;
    }
}

@compute @workgroup_size(64)
fn log_softmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    let s = row_start(r);
    let m = row_max(s);
    let lz = log(row_sum_exp(s, m));
    for (var k = 0u; k < p.axis; k++) {
        let i = s + k * p.inner;
        y[i] = a[i] - m - lz;
    }
}

@compute @workgroup_size(64)
fn softmax_back(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    let s = row_start(r);
    var d = 0.0;
    for (var k = 0u; k < p.axis; k++) {
        let i = s + k * p.inner;
        d += a[i] * b[i];
    }
    for (var k = 0u; k < p.axis; k++) {
        let i = s + k * p.inner;
        y[i] = a[i] * (b[i] - d);
    }
}

@compute @workgroup_size(64)
fn log_softmax_back(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    let s = row_start(r);
    var g = 0.0;
    for (var k = 0u; k < p.axis; k++) {
        g += b[s + k * p.inner];
    }
    for (var k = 0u; k < p.axis; k++) {
        let i = s + k * p.inner;
        y[i] = b[i] - exp(a[i]) * g;
    }
}
