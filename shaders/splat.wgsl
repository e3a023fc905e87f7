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
// and, where only hole counts are wanted (`Area(P)`, of a cloud that grows step by step; host
// side: src/render/coverage.rs), instead of splat and resolve:
//   cover_delta - per point, per camera: the number of footprints over each pixel (`covered`),
//                 changed by the points appended since the last update (their footprints in)
//                 and by old points whose density count changed (old footprint out, new in);
//                 no depth test, no 64-bit atomics.
//   count_holes - per pixel: pixels no footprint covers, summed per band.
// resolve and count_holes also count the recoverable holes per band (after the bands' own
// counts in `holes`): those `recoverable_mask` marks (laid out as the group's pixels; made on the
// host, src/render/region.rs), or every hole where no mask is given.
//
// llvmpipe pays about a microsecond per workgroup, so each invocation handles several points
// (PPI, lane-contiguous: point = block + r * 64 + lane) and resolve workgroups cover 1024
// pixels of one band (bands start at multiples of 1024 in the group's buffers).

const PPI: u32 = 8u; // splat and cover_delta spell out their 8 points
const RESOLVE_PPI: u32 = 16u;

// The footprint, pipeline constants (the host builds a pipeline per footprint in use, so the
// footprint's branches and the fixed square's loop bounds are constants to the driver):
// FOOTPRINT 0 = a fixed square of SQUARE pixels a side, 1 = adaptive (density) footprint.
override FOOTPRINT: u32;
override SQUARE: u32;

struct Params {
    num_points: u32,
    base_index: u32,
    num_cameras: u32,    // bands in this group
    _mode: u32,          // (FOOTPRINT)
    _size: u32,          // (SQUARE)
    hash_mask: u32,
    inv_cell: f32,
    cell: f32,
    radius_scale: f32,
    max_half_px: f32,
    first_chunk: u32,
    first: u32,          // the pass starts at this point of the chunk
    old_points: u32,     // cover_delta: points below this global index were covered before
    masked: u32,         // resolve, count_holes: 1 = recoverable holes are those of `recoverable_mask`
    _p1: u32,
    _p2: u32,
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
@group(0) @binding(9) var<storage, read_write> covered: array<atomic<u32>>;
@group(0) @binding(10) var<storage, read> counts_old: array<u32>;
@group(0) @binding(11) var<storage, read> recoverable_mask: array<u32>;

fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

fn cell_hash(p: vec3<f32>) -> u32 {
    let c = vec3<i32>(floor(p * params.inv_cell));
    let h = (u32(c.x) * 73856093u) ^ (u32(c.y) * 19349663u) ^ (u32(c.z) * 83492791u);
    return h & params.hash_mask;
}

// Index in the chunk of point r (of PPI) of invocation lid in workgroup wid.
fn point_of(wid: vec3<u32>, lid: u32, r: u32) -> u32 {
    return params.first + wid.x * 64u * PPI + r * 64u + lid;
}

fn point_pos(i: u32) -> vec3<f32> {
    return bitcast<vec3<f32>>(points[i].xyz);
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < PPI; r++) {
        let i = point_of(wid, lid, r);
        if (i >= params.num_points) {
            return;
        }
        let p = point_pos(i);
        if (is_finite(p.x) && is_finite(p.y) && is_finite(p.z)) {
            atomicAdd(&counts[cell_hash(p)], 1u);
        }
    }
}

// The pixels point p covers in band k: columns i0..=i1, rows j0..=j1 (band rows counted from
// the camera's first row), its camera depth z; ok = false where it covers none.
struct Rect {
    i0: i32,
    i1: i32,
    j0: i32,
    j1: i32,
    z: f32,
    ok: bool,
}

// Density-adaptive world radius of a point whose cell holds n points (0 for the fixed square).
fn radius_of(n: u32) -> f32 {
    if (FOOTPRINT == 1u) {
        return min(params.radius_scale * params.cell / sqrt(f32(max(n, 1u))), params.cell);
    }
    return 0.0;
}

fn point_radius(p: vec3<f32>) -> f32 {
    if (FOOTPRINT == 1u) {
        return radius_of(atomicLoad(&counts[cell_hash(p)]));
    }
    return 0.0;
}

fn footprint(c: Cam, p: vec3<f32>, radius: f32) -> Rect {
    var r: Rect;
    r.ok = false;
    let q = pinhole_apply(c.cam, p);
    let z = q.z;
    if (!(z > 0.0) || !is_finite(z)) {
        return r;
    }
    let uv = pinhole_project(c.cam, q);
    let u = uv.x;
    let v = uv.y;
    var hx = 0.0;
    var hy = 0.0;
    if (FOOTPRINT == 1u) {
        hx = min((c.cam.fx * radius) / z, params.max_half_px);
        hy = min((c.cam.fy * radius) / z, params.max_half_px);
    } else {
        hx = f32(SQUARE);
        hy = hx;
    }
    let w = f32(c.cam.width);
    let top = f32(c.row0);
    let bottom = f32(c.row0 + c.rows);
    // Reject far-off points before converting to integers.
    if (!(u > -hx - 1.0 && u < w + hx + 1.0 && v > top - hy - 1.0 && v < bottom + hy + 1.0)) {
        return r;
    }
    let iu = i32(floor(u));
    let iv = i32(floor(v));
    if (FOOTPRINT == 1u) {
        r.i0 = min(i32(ceil(u - hx - 0.5)), iu);
        r.i1 = max(i32(floor(u + hx - 0.5)), iu);
        r.j0 = min(i32(ceil(v - hy - 0.5)), iv);
        r.j1 = max(i32(floor(v + hy - 0.5)), iv);
    } else {
        let s = i32(SQUARE);
        r.i0 = iu - (s - 1) / 2;
        r.i1 = r.i0 + s - 1;
        r.j0 = iv - (s - 1) / 2;
        r.j1 = r.j0 + s - 1;
    }
    r.i0 = max(r.i0, 0);
    r.i1 = min(r.i1, i32(c.cam.width) - 1);
    r.j0 = max(r.j0, i32(c.row0));
    r.j1 = min(r.j1, i32(c.row0 + c.rows) - 1);
    r.z = z;
    r.ok = true;
    return r;
}

// A footprint's pixels are visited in one flat loop (row by row), so SIMD lanes with footprints
// of different shapes wait for the largest area, not for the tallest times the widest.
fn footprint_pixels(f: Rect) -> i32 {
    if (f.i1 < f.i0 || f.j1 < f.j0) {
        return 0;
    }
    return (f.i1 - f.i0 + 1) * (f.j1 - f.j0 + 1);
}

// (buffer index, column) of the footprint's first pixel, and of the pixel after `px`.
fn first_pixel(c: Cam, f: Rect) -> vec2<u32> {
    let row = c.offset + u32(f.j0 - i32(c.row0)) * c.cam.width;
    return vec2<u32>(row + u32(f.i0), u32(f.i0));
}

fn next_pixel(c: Cam, f: Rect, px: vec2<u32>) -> vec2<u32> {
    if (px.y < u32(f.i1)) {
        return px + vec2<u32>(1u);
    }
    return vec2<u32>(px.x + c.cam.width - u32(f.i1 - f.i0), u32(f.i0));
}

// This invocation's PPI points: positions, radii, and which exist and are finite.
struct Block {
    pos: array<vec3<f32>, PPI>,
    rad: array<f32, PPI>,
    live: array<bool, PPI>,
}

fn load_block(wid: vec3<u32>, lid: u32) -> Block {
    var b: Block;
    for (var r = 0u; r < PPI; r++) {
        let i = point_of(wid, lid, r);
        b.live[r] = false;
        if (i < params.num_points) {
            let p = point_pos(i);
            if (is_finite(p.x) && is_finite(p.y) && is_finite(p.z)) {
                b.live[r] = true;
                b.pos[r] = p;
                b.rad[r] = point_radius(p);
            }
        }
    }
    return b;
}

// Point r of the invocation's block into band c's z-buffer: an atomic max of its key over its
// footprint.
fn splat_point(c: Cam, b: Block, r: u32, wid: vec3<u32>, lid: u32) {
    let f = footprint(c, b.pos[r], b.rad[r]);
    if (b.live[r] && f.ok) {
        let index = params.base_index + point_of(wid, lid, r);
        let key = ~((u64(bitcast<u32>(f.z)) << 32u) | u64(index));
        var px = first_pixel(c, f);
        for (var q = footprint_pixels(f); q > 0; q--) {
            atomicMax(&zbuf[px.x], key);
            px = next_pixel(c, f, px);
        }
    }
}

// Bands are the outer loop (in splat and cover_delta), so a band is read once per PPI points
// and its index stays uniform. The PPI points are spelled out, one call each with a constant r:
// a loop over them is not unrolled (its body holds the footprint's loop), and indexing the
// block's arrays with a loop counter made the driver copy them to memory on every pass and
// gather from there per lane.
@compute @workgroup_size(64)
fn splat(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = load_block(wid, lid);
    for (var k = 0u; k < params.num_cameras; k++) {
        let c = cams[k];
        splat_point(c, b, 0u, wid, lid);
        splat_point(c, b, 1u, wid, lid);
        splat_point(c, b, 2u, wid, lid);
        splat_point(c, b, 3u, wid, lid);
        splat_point(c, b, 4u, wid, lid);
        splat_point(c, b, 5u, wid, lid);
        splat_point(c, b, 6u, wid, lid);
        splat_point(c, b, 7u, wid, lid);
    }
}

// Points of an invocation's block whose footprints change (cover_delta): a point appended
// since the last update adds its footprint; an old point whose cell's density count changed
// (adaptive footprint only) takes its old footprint (radius from counts_old) out and puts its
// new one in. (Not built on load_block: that computes every point's hash and new radius, which
// made the demo's area stage slower; docs/benchmarks.md.)
struct Delta {
    pos: array<vec3<f32>, PPI>,
    r_old: array<f32, PPI>,
    r_new: array<f32, PPI>,
    add: array<bool, PPI>,
    remove: array<bool, PPI>,
}

fn load_delta(wid: vec3<u32>, lid: u32) -> Delta {
    var d: Delta;
    for (var r = 0u; r < PPI; r++) {
        let i = point_of(wid, lid, r);
        d.add[r] = false;
        d.remove[r] = false;
        if (i < params.num_points) {
            let p = point_pos(i);
            if (is_finite(p.x) && is_finite(p.y) && is_finite(p.z)) {
                d.pos[r] = p;
                if (params.base_index + i >= params.old_points) {
                    d.add[r] = true;
                    d.r_new[r] = point_radius(p);
                } else if (FOOTPRINT == 1u) {
                    let h = cell_hash(p);
                    let ro = radius_of(counts_old[h]);
                    let rn = radius_of(atomicLoad(&counts[h]));
                    if (ro != rn) {
                        d.remove[r] = true;
                        d.add[r] = true;
                        d.r_old[r] = ro;
                        d.r_new[r] = rn;
                    }
                }
            }
        }
    }
    return d;
}

// The footprint (radius `radius`) of a point at p adds `delta` (1, or 2^32 - 1 to take one
// away) to the counts of the pixels it covers in band c.
fn cover_add(c: Cam, p: vec3<f32>, radius: f32, delta: u32) {
    let f = footprint(c, p, radius);
    if (f.ok) {
        var px = first_pixel(c, f);
        for (var q = footprint_pixels(f); q > 0; q--) {
            atomicAdd(&covered[px.x], delta);
            px = next_pixel(c, f, px);
        }
    }
}

fn cover_delta_point(c: Cam, d: Delta, r: u32) {
    if (d.remove[r]) {
        cover_add(c, d.pos[r], d.r_old[r], 0xffffffffu);
    }
    if (d.add[r]) {
        cover_add(c, d.pos[r], d.r_new[r], 1u);
    }
}

// Footprint counts of a growing cloud (see the top). Blocks without a change return at once,
// so a pass over every point costs little where few changed.
@compute @workgroup_size(64)
fn cover_delta(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let d = load_delta(wid, lid);
    var change = false;
    for (var r = 0u; r < PPI; r++) {
        change = change || d.add[r] || d.remove[r];
    }
    if (!change) {
        return;
    }
    for (var k = 0u; k < params.num_cameras; k++) {
        let c = cams[k];
        cover_delta_point(c, d, 0u);
        cover_delta_point(c, d, 1u);
        cover_delta_point(c, d, 2u);
        cover_delta_point(c, d, 3u);
        cover_delta_point(c, d, 4u);
        cover_delta_point(c, d, 5u);
        cover_delta_point(c, d, 6u);
        cover_delta_point(c, d, 7u);
    }
}

var<workgroup> wg_holes: atomic<u32>;
var<workgroup> wg_recoverable: atomic<u32>;

// Band b's hole count += the workgroup's `n.x`s and its recoverable count (at num_cameras + b)
// += their `n.y`s (one atomic each per workgroup). Called by every invocation in uniform
// control flow (it holds a barrier).
fn add_band_holes(b: u32, lid: u32, n: vec2<u32>) {
    if (n.x > 0u) {
        atomicAdd(&wg_holes, n.x);
    }
    if (n.y > 0u) {
        atomicAdd(&wg_recoverable, n.y);
    }
    workgroupBarrier();
    if (lid == 0u) {
        let t = atomicLoad(&wg_holes);
        if (t > 0u) {
            atomicAdd(&holes[b], t);
        }
        let r = atomicLoad(&wg_recoverable);
        if (r > 0u) {
            atomicAdd(&holes[params.num_cameras + b], r);
        }
    }
}

// A hole at pixel `local` of band c, as (hole, recoverable) counts: recoverable where the mask
// marks it, or where there is no mask.
fn hole_at(c: Cam, local: u32) -> vec2<u32> {
    let r = params.masked == 0u || recoverable_mask[c.offset + local] != 0u;
    return vec2<u32>(1u, select(0u, 1u, r));
}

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
    var holes_here = vec2<u32>(0u);
    for (var r = 0u; r < RESOLVE_PPI; r++) {
        let local = start - c.offset + r * 64u + lid;
        if (local < c.cam.width * c.rows) {
            let p = c.offset + local;
            let k = zread[p];
            if (k.x == 0u && k.y == 0u) {
                if (params.first_chunk == 1u) {
                    holes_here += hole_at(c, local);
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
    if (params.first_chunk == 1u) {
        add_band_holes(b, lid, holes_here);
    }
}

// Hole pixels per band: pixels whose footprint count (cover_delta) is zero (same workgroups as
// resolve).
@compute @workgroup_size(64)
fn count_holes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let start = wid.x * 64u * RESOLVE_PPI;
    let b = band_of(start);
    let c = cams[b];
    var holes_here = vec2<u32>(0u);
    for (var r = 0u; r < RESOLVE_PPI; r++) {
        let local = start - c.offset + r * 64u + lid;
        if (local < c.cam.width * c.rows && atomicLoad(&covered[c.offset + local]) == 0u) {
            holes_here += hole_at(c, local);
        }
    }
    add_band_holes(b, lid, holes_here);
}
