// Fully connected layer y = x W^T + b, x (N, I), W (O, I) (host side: src/nn/linear.rs, f64
// reference: src/nn/linear_cpu.rs). One invocation per output element; the nets' linear layers are
// small (actor-critic heads), so these loop over the reduced dimension directly.

struct Params {
    n: u32,
    i: u32,
    o: u32,
    has_bias: u32,
    add: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

// a = x, b = W; y (N, O)
@compute @workgroup_size(64)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x + gid.y * 65535u * 64u;
    if e >= p.n * p.o {
        return;
    }
    let n = e / p.o;
    let o = e % p.o;
    var s = 0.0;
    for (var k = 0u; k < p.i; k++) {
        s += a[n * p.i + k] * b[o * p.i + k];
    }
    if p.has_bias != 0u {
        s += bias[o];
    }
    y[e] = s;
}

// a = dy (N, O), b = W; y = dx (N, I)
@compute @workgroup_size(64)
fn backward_data(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x + gid.y * 65535u * 64u;
    if e >= p.n * p.i {
        return;
    }
    let n = e / p.i;
    let k = e % p.i;
    var s = 0.0;
    for (var o = 0u; o < p.o; o++) {
        s += a[n * p.o + o] * b[o * p.i + k];
    }
    if p.add != 0u {
        s += y[e];
    }
    y[e] = s;
}

// a = dy (N, O), b = x (N, I); y = dW (O, I), accumulated (db comes from reduce.wgsl)
@compute @workgroup_size(64)
fn backward_weight(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x + gid.y * 65535u * 64u;
    if e >= p.o * p.i {
        return;
    }
    let o = e / p.i;
    let k = e % p.i;
    var s = 0.0;
    for (var n = 0u; n < p.n; n++) {
        s += a[n * p.o + o] * b[n * p.i + k];
    }
    y[e] += s;
}
