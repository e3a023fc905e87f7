// Batched matrix product C[b] = op(A[b]) op(B[b]), op = identity or transpose (host side:
// src/nn/matmul.rs, f64 reference: src/nn/matmul_cpu.rs). Each invocation computes 4
// consecutive columns of one row of C; adjacent invocations take adjacent column groups, so
// the loads of B (untransposed) are lane-contiguous.

struct Params {
    batch: u32,
    m: u32,
    n: u32,
    k: u32,
    ta: u32,   // A stored (K, M) per batch item
    tb: u32,   // B stored (N, K) per batch item
    groups_n: u32, // ceil(n / 4)
    _p: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;

@compute @workgroup_size(64)
fn bmm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x + gid.y * 65535u * 64u;
    let rows = p.batch * p.m;
    if t >= rows * p.groups_n {
        return;
    }
    let jg = t % p.groups_n;
    let row = t / p.groups_n;
    let i = row % p.m;
    let bi = row / p.m;
    let j0 = jg * 4u;
    let a0 = bi * p.m * p.k;
    let b0 = bi * p.k * p.n;
    var acc = vec4<f32>(0.0);
    var jj: array<u32, 4>;
    var ok = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        let j = min(j0 + q, p.n - 1u);
        jj[q] = j;
        ok[q] = select(0.0, 1.0, j0 + q < p.n);
    }
    for (var kk = 0u; kk < p.k; kk++) {
        let av = select(a[a0 + i * p.k + kk], a[a0 + kk * p.m + i], p.ta != 0u);
        var bv: vec4<f32>;
        for (var q = 0u; q < 4u; q++) {
            bv[q] = select(b[b0 + kk * p.n + jj[q]], b[b0 + jj[q] * p.k + kk], p.tb != 0u);
        }
        acc += av * bv;
    }
    for (var q = 0u; q < 4u; q++) {
        if j0 + q < p.n {
            c[(bi * p.m + i) * p.n + j0 + q] = acc[q];
        }
    }
}

// The last two axes swapped: c[b, j, i] = a[b, i, j] for (batch, m, n) = (B, rows, cols) of a.
@compute @workgroup_size(64)
fn transpose(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x + gid.y * 65535u * 64u;
    if t >= p.batch * p.m * p.n {
        return;
    }
    // t indexes the output (B, n, m) row-major, so stores are contiguous
    let i = t % p.m;
    let j = (t / p.m) % p.n;
    let bi = t / (p.m * p.n);
    c[t] = a[(bi * p.m + i) * p.n + j];
}
