// Optimiser steps and gradient clipping (host side: src/nn/optim.rs, f64 reference:
// src/nn/optim_cpu.rs). One invocation per parameter element.
//
//   clip_scale  s = min(1, max_norm / (sqrt(sum g^2) + 1e-6)) from the summed squares
//   adam        g' = g s (+ wd p for Adam); m = b1 m + (1-b1) g'; v = b2 v + (1-b2) g'^2;
//               p -= lr (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)  (AdamW first p *= 1 - lr wd)

struct Params {
    count: u32,
    decoupled: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    bias1: f32, // 1 - beta1^t
    bias2: f32, // 1 - beta2^t
    max_norm: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> param: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;
@group(0) @binding(5) var<storage, read_write> clip: array<f32>; // [sum of squares, scale]

@compute @workgroup_size(1)
fn clip_scale() {
    let norm = sqrt(clip[0]);
    clip[1] = select(1.0, min(1.0, p.max_norm / (norm + 1e-6)), p.max_norm > 0.0);
}

@compute @workgroup_size(64)
fn adam(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= p.count {
        return;
    }
    var x = param[i];
    var g = grad[i] * clip[1];
    if p.decoupled != 0u {
        x *= 1.0 - p.lr * p.weight_decay;
    } else {
        g += p.weight_decay * x;
    }
    let mi = p.beta1 * m[i] + (1.0 - p.beta1) * g;
    let vi = p.beta2 * v[i] + (1.0 - p.beta2) * g * g;
    m[i] = mi;
    v[i] = vi;
    param[i] = x - p.lr * (mi / p.bias1) / (sqrt(vi / p.bias2) + p.eps);
}
