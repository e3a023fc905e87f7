// Reductions (host side: src/nn/reduce.rs). Two stages so no invocation loops long:
//   channel_partial  part[c][k] = sum over every n and the positions q of chunk k of the plane
//                    of a[n,c,q] * (b[n,c,q] if p.with_b = 1, b[n,0,q] if 2: a one-channel
//                    mask) for an (N, C, P) tensor; chunks of `chunk` positions (no
//                    per-element index division)
//   sum_partial      part[k] = sum_{i in chunk k} a[i] * (b[i] if p.with_b)  (a flat sum)
//   finish           y[r] = p.alpha * sum_k part[r][k] (+ y[r] if p.add)

struct Params {
    n: u32,
    channels: u32,
    plane: u32,
    chunk: u32,
    chunks: u32,
    with_b: u32,
    alpha: f32,
    add: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

// gid.x = chunk, gid.y = channel
@compute @workgroup_size(64)
fn channel_partial(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    let c = gid.y;
    if k >= p.chunks {
        return;
    }
    let lo = k * p.chunk;
    let hi = min(p.plane, lo + p.chunk);
    var s = 0.0;
    for (var n = 0u; n < p.n; n++) {
        let base = (n * p.channels + c) * p.plane;
        let bbase = select(base, n * p.plane, p.with_b == 2u);
        for (var q = lo; q < hi; q++) {
            var v = a[base + q];
            if p.with_b != 0u {
                v *= b[bbase + q];
            }
            s += v;
        }
    }
    y[c * p.chunks + k] = s;
}

@compute @workgroup_size(64)
fn sum_partial(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * 65535u * 64u;
    if k >= p.chunks {
        return;
    }
    let lo = k * p.chunk;
    let hi = min(p.n, lo + p.chunk);
    var s = 0.0;
    for (var i = lo; i < hi; i++) {
        var v = a[i];
        if p.with_b != 0u {
            v *= b[i];
        }
        s += v;
    }
    y[k] = s;
}

// a = partials (rows x chunks), y = result (rows); p.channels = rows
@compute @workgroup_size(64)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= p.channels {
        return;
    }
    var s = 0.0;
    for (var k = 0u; k < p.chunks; k++) {
        s += a[r * p.chunks + k];
    }
    s *= p.alpha;
    if p.add != 0u {
        s += y[r];
    }
    y[r] = s;
}
