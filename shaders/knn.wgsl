// Exact nearest-neighbour search in a uniform grid (host side: src/eval/knn.rs).
//
// The target cloud is sorted by grid cell on the host (counting sort); `cell_start[c]..
// cell_start[c + 1]` are the points of cell c, each `vec4<u32>(xyz bits, original index)`. A query
// scans shells of cells at Chebyshev distance k = 0, 1, 2, ... around its (clamped) cell. After
// shell k every unvisited point is at least k * cell away, so the search stops once the best
// squared distance is <= (k * cell)^2. Queries still open after `max_rings` report index
// 0xffffffff and are finished on the host by the kd-tree.
// Each invocation answers QPI queries (llvmpipe pays per workgroup).

const QPI: u32 = 4u;

struct Params {
    origin: vec3<f32>,
    cell: f32,
    dims: vec3<u32>,
    num_queries: u32,
    max_rings: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> targets: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> cell_start: array<u32>;
@group(0) @binding(3) var<storage, read> queries: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> result: array<vec2<u32>>;

struct Best {
    d2: f32,
    index: u32,
}

fn scan_cell(q: vec3<f32>, c: vec3<i32>, best_in: Best) -> Best {
    var best = best_in;
    let d = vec3<i32>(params.dims);
    if (any(c < vec3<i32>(0)) || any(c >= d)) {
        return best;
    }
    let id = (u32(c.z) * params.dims.y + u32(c.y)) * params.dims.x + u32(c.x);
    let end = cell_start[id + 1u];
    for (var i = cell_start[id]; i < end; i++) {
        let t = targets[i];
        let v = bitcast<vec3<f32>>(t.xyz) - q;
        let d2 = dot(v, v);
        let idx = t.w;
        if (d2 < best.d2 || (d2 == best.d2 && idx < best.index)) {
            best = Best(d2, idx);
        }
    }
    return best;
}

// No `return` inside the loops (here and in `query`): with early returns llvmpipe (Mesa 22.3)
// gave about one query in 4 M the result of the query 64 before it, the same lane's previous
// QPI round (found comparing against the kd-tree on 50 M queries; a small case did not show it).
fn nearest(q: vec3<f32>) -> vec2<u32> {
    let maxc = vec3<f32>(params.dims) - vec3<f32>(1.0);
    let cf = clamp(floor((q - params.origin) / params.cell), vec3<f32>(0.0), maxc);
    let c = vec3<i32>(cf);
    var best = Best(3.4e38, 0xffffffffu);
    let max_rings = i32(params.max_rings);
    var settled = false;
    for (var k = 0; k <= max_rings && !settled; k++) {
        for (var dz = -k; dz <= k; dz++) {
            for (var dy = -k; dy <= k; dy++) {
                let full = abs(dz) == k || abs(dy) == k;
                var dx = -k;
                loop {
                    best = scan_cell(q, c + vec3<i32>(dx, dy, dz), best);
                    if (full || k == 0) {
                        dx += 1;
                    } else {
                        dx += 2 * k;
                    }
                    if (dx > k) {
                        break;
                    }
                }
            }
        }
        let reach = f32(k) * params.cell;
        settled = best.index != 0xffffffffu && best.d2 <= reach * reach;
    }
    return vec2<u32>(bitcast<u32>(best.d2), select(0xffffffffu, best.index, settled));
}

@compute @workgroup_size(64)
fn query(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < QPI; r++) {
        let i = wid.x * 64u * QPI + r * 64u + lid;
        if (i < params.num_queries) {
            result[i] = nearest(queries[i].xyz);
        }
    }
}
