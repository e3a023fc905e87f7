// Element-wise binary ops with NumPy broadcasting over up to 8 dimensions, and the sums that
// take a gradient back to a broadcast operand's shape (host side: src/nn/broadcast.rs, f64
// reference: src/nn/broadcast_cpu.rs). `binary`: EPI output elements per invocation;
// `reduce_to`: one invocation per element of the reduced operand.
//
//   binary     y[i] = a[ia] op b[ib], op: 0 add, 1 subtract, 2 multiply; ia, ib follow the
//              operands' strides per output dimension (0 where an operand is broadcast)
//   reduce_to  y[j] = sum of g[i] over every output position i that reads element j of a
//              broadcast operand (strides of g per kept dimension in `sa`, the summed
//              dimensions' sizes and strides in `dims` / `sb`)

struct Params {
    count: u32,
    rank: u32,
    op: u32,
    inner: u32,      // reduce_to: number of summed dimensions
    dims: array<vec4<u32>, 2>, // binary: output sizes; reduce_to: sizes of the kept dims, then the summed ones
    sa: array<vec4<u32>, 2>,   // binary: strides of a; reduce_to: strides of g for the kept dims
    sb: array<vec4<u32>, 2>,   // binary: strides of b; reduce_to: strides of g for the summed dims
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

fn at8(v: array<vec4<u32>, 2>, k: u32) -> u32 {
    return v[k / 4u][k % 4u];
}

// Elements per invocation, lane-contiguous (llvmpipe pays about a microsecond per
// workgroup); the host's `elementwise::EPI`.
const EPI: u32 = 16u;

@compute @workgroup_size(64)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < EPI; r++) {
        let i = (wid.x + wid.y * 65535u) * 64u * EPI + r * 64u + lid;
        if i >= p.count {
            return;
        }
        // The host merges dimensions: same shapes are rank 1 with unit strides, read
        // lane-contiguously (no division, no gather); elsewhere a division per dimension
        // but the outermost.
        var x: f32;
        var z: f32;
        if p.rank == 1u && p.sa[0].x == 1u && p.sb[0].x == 1u {
            x = a[i];
            z = b[i];
        } else {
            var rest = i;
            var ia = 0u;
            var ib = 0u;
            for (var k = p.rank; k > 1u; k--) {
                let d = at8(p.dims, k - 1u);
                let c = rest % d;
                rest = rest / d;
                ia += c * at8(p.sa, k - 1u);
                ib += c * at8(p.sb, k - 1u);
            }
            // the outermost index is what is left (i < count)
            ia += rest * p.sa[0].x;
            ib += rest * p.sb[0].x;
            x = a[ia];
            z = b[ib];
        }
        var v = x + z;
        if p.op == 1u {
            v = x - z;
        } else if p.op == 2u {
            v = x * z;
        }
        y[i] = v;
    }
}

// a = g; one invocation per element of the reduced operand (the kept dims, row-major).
@compute @workgroup_size(64)
fn reduce_to(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x + gid.y * 65535u * 64u;
    if j >= p.count {
        return;
    }
    var rest = j;
    var base = 0u;
    for (var k = p.rank; k > 0u; k--) {
        let d = at8(p.dims, k - 1u);
        base += (rest % d) * at8(p.sa, k - 1u);
        rest = rest / d;
    }
    var total = 1u;
    for (var k = 0u; k < p.inner; k++) {
        total *= at8(p.dims, p.rank + k);
    }
    var s = 0.0;
    for (var r = 0u; r < total; r++) {
        var q = r;
        var off = base;
        for (var k = p.inner; k > 0u; k--) {
            let d = at8(p.dims, p.rank + k - 1u);
            off += (q % d) * at8(p.sb, k - 1u);
            q = q / d;
        }
        s += a[off];
    }
    y[j] = s;
}
