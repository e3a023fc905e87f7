// Batched matrix product C[b] = op(A[b]) op(B[b]), op = identity or transpose (host side:
// src/nn/matmul.rs, f64 reference: src/nn/matmul_cpu.rs). Each invocation computes a 4x4 tile
// of C (4 rows, 4 consecutive columns) with 16 accumulators: per step of the inner dimension it
// loads 4 values of A and 4 of B for 16 multiply-adds. Adjacent invocations take adjacent column
// groups of the same rows, so B's loads are lane-contiguous and A's are the same for the lanes
// of a row group. The transposes are pipeline constants (`TA`, `TB`), so the loads are chosen
// when the pipeline is built; the host hands a transposed B over as (K, N) (one `transpose`
// first), since its strided loads would be a gather per lane.

struct Params {
    batch: u32,
    m: u32,
    n: u32,
    k: u32,
    ta: u32,   // A stored (K, M) per batch item
    tb: u32,   // B stored (N, K) per batch item
    groups_n: u32, // ceil(n / 4)
    groups_m: u32, // ceil(m / 4)
}

override TA: u32 = 0u;
override TB: u32 = 0u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;

@compute @workgroup_size(64)
fn bmm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x + gid.y * 65535u * 64u;
    let tiles = p.groups_m * p.groups_n;
    if t >= p.batch * tiles {
        return;
    }
    let jg = t % p.groups_n;
    let ig = (t / p.groups_n) % p.groups_m;
    let bi = t / tiles;
    let i0 = ig * 4u;
    let j0 = jg * 4u;
    let a0 = bi * p.m * p.k;
    let b0 = bi * p.k * p.n;
    // rows and columns past the edge read the last one (their results are not stored)
    var ii: array<u32, 4>;
    var jj: array<u32, 4>;
    for (var q = 0u; q < 4u; q++) {
        ii[q] = min(i0 + q, p.m - 1u);
        jj[q] = min(j0 + q, p.n - 1u);
    }
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var kk = 0u; kk < p.k; kk++) {
        var av: vec4<f32>;
        var bv: vec4<f32>;
        for (var q = 0u; q < 4u; q++) {
            if TA != 0u {
                av[q] = a[a0 + kk * p.m + ii[q]];
            } else {
                av[q] = a[a0 + ii[q] * p.k + kk];
            }
            if TB != 0u {
                bv[q] = b[b0 + jj[q] * p.k + kk];
            } else {
                bv[q] = b[b0 + kk * p.n + jj[q]];
            }
        }
        acc0 += av.x * bv;
        acc1 += av.y * bv;
        acc2 += av.z * bv;
        acc3 += av.w * bv;
    }
    let acc = array<vec4<f32>, 4>(acc0, acc1, acc2, acc3);
    for (var r = 0u; r < 4u; r++) {
        if i0 + r < p.m {
            let row = (bi * p.m + i0 + r) * p.n;
            for (var q = 0u; q < 4u; q++) {
                if j0 + q < p.n {
                    c[row + j0 + q] = acc[r][q];
                }
            }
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
