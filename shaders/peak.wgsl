// Arithmetic ceiling of the device for the kernels' style (host side: src/nn/bench.rs): each
// invocation runs `iters` steps of 8 independent vec4 multiply-adds on registers, no memory
// traffic, so `cssc bench --filter fma_peak` tells what fraction of it a layer reaches.

struct Params {
    iters: u32,
    count: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn fma_peak(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = f32(gid.x % 1024u) * 1e-3;
    var a0 = vec4<f32>(s);
    var a1 = a0 + 0.1;
    var a2 = a0 + 0.2;
    var a3 = a0 + 0.3;
    var a4 = a0 + 0.4;
    var a5 = a0 + 0.5;
    var a6 = a0 + 0.6;
    var a7 = a0 + 0.7;
    let w = vec4<f32>(0.999, 0.998, 0.997, 0.996);
    let v = vec4<f32>(0.001);
    for (var i = 0u; i < p.iters; i++) {
        a0 = fma(a0, w, v);
        a1 = fma(a1, w, v);
        a2 = fma(a2, w, v);
        a3 = fma(a3, w, v);
        a4 = fma(a4, w, v);
        a5 = fma(a5, w, v);
        a6 = fma(a6, w, v);
        a7 = fma(a7, w, v);
    }
    if gid.x < p.count {
        y[gid.x] = dot(a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7, vec4<f32>(1.0));
    }
}
