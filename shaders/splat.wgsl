// Z-buffered point splatting: N points into K cameras at once (host side: src/render/splat.rs,
// CPU reference: src/render/splat_cpu.rs).
//
// Passes, all over one chunk of points at a time:
//   count   - adaptive footprint only: points per hashed world cell (density estimate).
//   splat   - per point, per camera: project, cover the footprint's pixels with an atomic max
//             of ~(depth_bits << 32 | point_index) == atomic min of (depth, index): the nearest
//             point wins and a depth tie goes to the lower index. Zeroed buffer = empty.
//   resolve - per pixel: depth and hole from the winning key; color/label when the winner lies
//             in the current chunk; per-camera hole count (first chunk only).
//
// llvmpipe pays about a microsecond per workgroup, so each invocation handles several points
// (PPI, lane-contiguous: point = block + r * 64 + lane) and resolve workgroups cover 1024
// pixels of one band (bands start at multiples of 1024 in the group's buffers).

const PPI: u32 = 8u;
const RESOLVE_PPI: u32 = 16u;

struct Params {
    num_points: u32,
    base_index: u32,
    num_cameras: u32,    // bands in this group
    mode: u32,          // 0 = fixed square of `size` pixels, 1 = adaptive (density) footprint
    size: u32,
    hash_mask: u32,
    inv_cell: f32,
    cell: f32,
    radius_scale: f32,
    max_half_px: f32,
    first_chunk: u32,
    _pad: u32,
}

// One camera band: rows [row0, row0 + rows) of a camera, stored at `offset` in its buffers.
//#include pinhole

struct Cam {
    cam: Pinhole,       // camera_from_world
    rows: u32,
    row0: u32,
    offset: u32,
    _p: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> cams: array<Cam, 512>;
@group(0) @binding(2) var<storage, read> points: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read_write> zbuf: array<atomic<u64>>;
@group(0) @binding(4) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read> zread: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(7) var<storage, read_write> out_attr: array<u32>;
@group(0) @binding(8) var<storage, read_write> holes: array<atomic<u32>>;

fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

fn cell_hash(p: vec3<f32>) -> u32 {
    let c = vec3<i32>(floor(p * params.inv_cell));
    let h = (u32(c.x) * 73856093u) ^ (u32(c.y) * 19349663u) ^ (u32(c.z) * 83492791u);
    return h & params.hash_mask;
}

fn point_pos(i: u32) -> vec3<f32> {
    return bitcast<vec3<f32>>(points[i].xyz);
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < PPI; r++) {
        let i = wid.x * 64u * PPI + r * 64u + lid;
        if (i >= params.num_points) {
            return;
        }
        let p = point_pos(i);
        if (is_finite(p.x) && is_finite(p.y) && is_finite(p.z)) {
            atomicAdd(&counts[cell_hash(p)], 1u);
        }
    }
}

@compute @workgroup_size(64)
fn splat(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < PPI; r++) {
        let i = wid.x * 64u * PPI + r * 64u + lid;
        if (i >= params.num_points) {
            return;
        }
        splat_point(i);
    }
}

fn splat_point(i: u32) {
    let p = point_pos(i);
    if (!(is_finite(p.x) && is_finite(p.y) && is_finite(p.z))) {
        return;
    }
    var radius = 0.0;
    if (params.mode == 1u) {
        let n = max(atomicLoad(&counts[cell_hash(p)]), 1u);
        radius = min(params.radius_scale * params.cell / sqrt(f32(n)), params.cell);
    }
    let index = params.base_index + i;
    for (var k = 0u; k < params.num_cameras; k++) {
        let c = cams[k];
        let q = pinhole_apply(c.cam, p);
        let z = q.z;
        if (!(z > 0.0) || !is_finite(z)) {
            continue;
        }
        let uv = pinhole_project(c.cam, q);
        let u = uv.x;
        let v = uv.y;
        var hx = 0.0;
        var hy = 0.0;
        if (params.mode == 1u) {
            hx = min((c.cam.fx * radius) / z, params.max_half_px);
            hy = min((c.cam.fy * radius) / z, params.max_half_px);
        } else {
            hx = f32(params.size);
            hy = hx;
        }
        let w = f32(c.cam.width);
        let top = f32(c.row0);
        let bottom = f32(c.row0 + c.rows);
        // Reject far-off points before converting to integers.
        if (!(u > -hx - 1.0 && u < w + hx + 1.0 && v > top - hy - 1.0 && v < bottom + hy + 1.0)) {
            continue;
        }
        let iu = i32(floor(u));
        let iv = i32(floor(v));
        var i0 = iu;
        var i1 = iu;
        var j0 = iv;
        var j1 = iv;
        if (params.mode == 1u) {
            i0 = min(i32(ceil(u - hx - 0.5)), iu);
            i1 = max(i32(floor(u + hx - 0.5)), iu);
            j0 = min(i32(ceil(v - hy - 0.5)), iv);
            j1 = max(i32(floor(v + hy - 0.5)), iv);
        } else {
            let s = i32(params.size);
            i0 = iu - (s - 1) / 2;
            i1 = i0 + s - 1;
            j0 = iv - (s - 1) / 2;
            j1 = j0 + s - 1;
        }
        i0 = max(i0, 0);
        i1 = min(i1, i32(c.cam.width) - 1);
        j0 = max(j0, i32(c.row0));
        j1 = min(j1, i32(c.row0 + c.rows) - 1);
        let key = ~((u64(bitcast<u32>(z)) << 32u) | u64(index));
        for (var jj = j0; jj <= j1; jj++) {
            let row = c.offset + u32(jj - i32(c.row0)) * c.cam.width;
            for (var ii = i0; ii <= i1; ii++) {
                atomicMax(&zbuf[row + u32(ii)], key);
            }
        }
    }
}

var<workgroup> wg_holes: atomic<u32>;

// The band whose pixels start at or before `px` (bands are sorted by offset).
fn band_of(px: u32) -> u32 {
    var lo = 0u;
    var hi = params.num_cameras - 1u;
    while (lo < hi) {
        let mid = (lo + hi + 1u) / 2u;
        if (cams[mid].offset <= px) {
            lo = mid;
        } else {
            hi = mid - 1u;
        }
    }
    return lo;
}

@compute @workgroup_size(64)
fn resolve(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let start = wid.x * 64u * RESOLVE_PPI;
    let b = band_of(start);
    let c = cams[b];
    var holes_here = 0u;
    for (var r = 0u; r < RESOLVE_PPI; r++) {
        let local = start - c.offset + r * 64u + lid;
        if (local < c.cam.width * c.rows) {
            let p = c.offset + local;
            let k = zread[p];
            if (k.x == 0u && k.y == 0u) {
                holes_here++;
                if (params.first_chunk == 1u) {
                    out_depth[p] = 0.0;
                    out_attr[p] = 0u;
                }
            } else {
                let index = ~k.x;
                if (params.first_chunk == 1u) {
                    out_depth[p] = bitcast<f32>(~k.y);
                }
                if (index >= params.base_index && index - params.base_index < params.num_points) {
                    out_attr[p] = points[index - params.base_index].w;
                }
            }
        }
    }
    if (params.first_chunk == 1u && holes_here > 0u) {
        atomicAdd(&wg_holes, holes_here);
    }
    workgroupBarrier();
    if (lid == 0u && params.first_chunk == 1u) {
        let n = atomicLoad(&wg_holes);
        if (n > 0u) {
            atomicAdd(&holes[b], n);
        }
    }
}
