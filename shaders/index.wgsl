// Indexing along the last axis of (R, C) rows (host side: src/nn/index.rs, f64 reference:
// src/nn/index_cpu.rs). Indices are stored as f32 (exact below 2^24).
//
//   argmax   out[r] = the first k with x[r, k] = max_k x[r, k]
//   gather   out[r] = x[r, idx[r]]
//   scatter  out[r, k] = g[r] where k = idx[r], else 0   (the gradient of gather)

struct Params {
    rows: u32,
    cols: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> idx: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn argmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    var best = 0u;
    var v = x[r * p.cols];
    for (var k = 1u; k < p.cols; k++) {
        let q = x[r * p.cols + k];
        if q > v {
            v = q;
            best = k;
        }
    }
    out[r] = f32(best);
}

@compute @workgroup_size(64)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x + gid.y * 65535u * 64u;
    if r >= p.rows {
        return;
    }
    let k = min(u32(idx[r]), p.cols - 1u);
    out[r] = x[r * p.cols + k];
}

// x = g (R); one invocation per output element (R, C)
@compute @workgroup_size(64)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= p.rows * p.cols {
        return;
    }
    let r = i / p.cols;
    out[i] = select(0.0, x[r], u32(idx[r]) == i % p.cols);
}
