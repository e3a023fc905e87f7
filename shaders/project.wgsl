// The differentiable projection layer, forward (host side: src/volume/project.rs, f64
// reference: src/volume/project_cpu.rs; the backward is project_backward.wgsl). One ray per
// pixel centre through a volume of empty probabilities V (X,Y,Z) and class logits s (X,Y,Z,C),
// Amanatides-Woo traversal over the voxels crossed with non-zero length; d_k is the camera z
// where the ray enters voxel k.
//   P_k = (1 - V_k) prod_{j<k} V_j,  D = sum_k P_k d_k + prod_k V_k * far,  S = sum_k P_k softmax(s_k)
//
//   pack_volume - per voxel: the packed row (V, softmax(s) in 16-bit fixed point; raywalk's
//                 row_vec4s), so a ray step reads one short contiguous row (the softmax once per
//                 voxel, shared by every ray and camera).
//   pack_bricks - per brick of BRICK^3 voxels: 1 where every voxel is fully transparent (V = 1),
//                 and after the flags one word: whether any brick is (a volume net's output
//                 never is exactly 1; such volumes run `forward` without the brick test).
//   forward     - per pixel of every camera: D and S, composited into vec4 registers; fully
//                 transparent voxels (V = 1) add nothing and are stepped over.
//   forward_bricked - the same, and inside a clear brick the walk steps on without reading
//                 rows (what a ray crosses there adds nothing).
//   preview     - per pixel of the outputs: the class a preview picture shows (for reports:
//                 a word back per pixel instead of C probabilities).

//#include pinhole

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> cams: array<Cam, 256>;
@group(0) @binding(2) var<storage, read> vol_v: array<f32>;
@group(0) @binding(3) var<storage, read> vol_s: array<f32>;
@group(0) @binding(5) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(6) var<storage, read_write> out_seg: array<f32>;
@group(0) @binding(11) var rows0: texture_3d<u32>;
@group(0) @binding(14) var rows1: texture_3d<u32>;
@group(0) @binding(15) var rows2: texture_3d<u32>;
@group(0) @binding(7) var rows_out0: texture_storage_3d<rgba32uint, write>;
@group(0) @binding(8) var rows_out1: texture_storage_3d<rgba32uint, write>;
@group(0) @binding(9) var rows_out2: texture_storage_3d<rgba32uint, write>;
@group(0) @binding(12) var<storage, read_write> bricks_out: array<atomic<u32>>;
@group(0) @binding(13) var<storage, read> bricks: array<u32>;
@group(0) @binding(16) var<storage, read_write> out_preview: array<u32>;

//#include raywalk

// Per voxel its packed row (raywalk's row_vec4s, into the row textures rows_out0..2): V's bits,
// then the class probabilities in 16-bit fixed point two to a word (units of 1/65535,
// unpack2x16unorm's), zero past the last class. Each is rounded to nearest; while `fix` (65535
// minus the rounded row's sum) is above zero, one unit more for each class rounded down (below
// zero: one less for each rounded up), so that a row's probabilities sum to exactly 1 and each
// stays within one unit of sigma_k (the remainders x - round(x) sum to `fix` and lie in [-1/2,
// 1/2], so at least 2 |fix| classes were rounded the way that needs undoing).
@compute @workgroup_size(64)
fn pack_volume(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = params.dims.x * params.dims.y * params.dims.z;
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= n) {
        return;
    }
    let sm = softmax_of(i);
    var x = sm.e;
    let scale = 65535.0 / sm.z;
    var total = 0;
    for (var k = 0u; k < MAX_C; k++) {
        x[k] *= scale;
        total += i32(min(round(x[k]), 65535.0));
    }
    var fix = 65535 - total;
    var w: array<u32, 12>;
    w[0] = bitcast<u32>(vol_v[i]);
    for (var k = 0u; k < MAX_C; k++) {
        var u = i32(min(round(x[k]), 65535.0));
        if (fix > 0 && f32(u) < x[k]) {
            u += 1;
            fix -= 1;
        } else if (fix < 0 && f32(u) > x[k]) {
            u -= 1;
            fix += 1;
        }
        w[1u + k / 2u] |= u32(u) << (16u * (k % 2u));
    }
    let n4 = row_vec4s();
    let d = params.dims;
    let t = vec3<u32>(i % d.z, (i / d.z) % d.y, i / (d.y * d.z));
    textureStore(rows_out0, t, vec4<u32>(w[0], w[1], w[2], w[3]));
    if (n4 > 1u) {
        textureStore(rows_out1, t, vec4<u32>(w[4], w[5], w[6], w[7]));
    }
    if (n4 > 2u) {
        textureStore(rows_out2, t, vec4<u32>(w[8], w[9], w[10], w[11]));
    }
}

const BRICK: u32 = 4u;

fn brick_dims() -> vec3<u32> {
    return (params.dims + vec3<u32>(BRICK - 1u)) / BRICK;
}

fn brick_index(cell: vec3<u32>) -> u32 {
    let b = cell / BRICK;
    let bd = brick_dims();
    return (b.x * bd.y + b.y) * bd.z + b.z;
}

@compute @workgroup_size(64)
fn pack_bricks(@builtin(global_invocation_id) gid: vec3<u32>) {
    let bd = brick_dims();
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= bd.x * bd.y * bd.z) {
        return;
    }
    let b = vec3<u32>(i / (bd.y * bd.z), (i / bd.z) % bd.y, i % bd.z);
    let lo = b * BRICK;
    let hi = min(lo + vec3<u32>(BRICK), params.dims);
    var clear = 1u;
    for (var x = lo.x; x < hi.x; x++) {
        for (var y = lo.y; y < hi.y; y++) {
            for (var z = lo.z; z < hi.z; z++) {
                if (vol_v[(x * params.dims.y + y) * params.dims.z + z] != 1.0) {
                    clear = 0u;
                }
            }
        }
    }
    atomicStore(&bricks_out[i], clear);
    // The word after the flags: whether any brick is clear (else the forward never looks).
    if (clear == 1u) {
        atomicOr(&bricks_out[bd.x * bd.y * bd.z], 1u);
    }
}

// Classes 4j-1 .. 4j+2 of pixel p from the accumulated row chunk j (its element 0 is V's slot).
fn store_chunk(p: u32, j: u32, a: vec4<f32>) {
    let c = CLASSES;
    for (var e = 0u; e < 4u; e++) {
        let q = 4u * j + e;
        if (q >= 1u && q <= c) {
            out_seg[p * c + q - 1u] = a[e];
        }
    }
}

@compute @workgroup_size(64)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    project_rays(wid, lid, false);
}

// The same with clear bricks stepped through (for volumes that have some: the host reads the
// flag once per volume; the plain loop above pays nothing for them).
@compute @workgroup_size(64)
fn forward_bricked(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    project_rays(wid, lid, true);
}

fn project_rays(wid: vec3<u32>, lid: u32, any_clear: bool) {
    let r4 = row_len();
    for (var r = 0u; r < RPI; r++) {
        let p = pixel_index(wid, lid, r);
        if (p >= params.total_pixels) {
            break;
        }
        var a0 = vec4<f32>(0.0);
        var a1 = vec4<f32>(0.0);
        var a2 = vec4<f32>(0.0);
        var a3 = vec4<f32>(0.0);
        var a4 = vec4<f32>(0.0);
        var depth = 0.0;
        var trans = 1.0;
        var w = walk_start(pixel_ray(p));
        if (w.alive) {
            var brick = 0xffffffffu;
            var clear = false;
            loop {
                if (any_clear) {
                    let bi = brick_index(vec3<u32>(w.cell));
                    if (bi != brick) {
                        brick = bi;
                        clear = bricks[bi] == 1u;
                    }
                }
                if (clear) {
                    // A transparent brick: step through it without reading rows (what the
                    // ray crosses there adds nothing).
                    let b = w.cell / vec3<i32>(i32(BRICK));
                    var inside = true;
                    loop {
                        if (!walk_next(&w)) {
                            inside = false;
                            break;
                        }
                        if (any(w.cell / vec3<i32>(i32(BRICK)) != b)) {
                            break;
                        }
                    }
                    if (!inside) {
                        break;
                    }
                    continue;
                }
                if (walk_crosses(w)) {
                    let head = row_head(w.cell);
                    let empty = bitcast<f32>(head.x);
                    if (empty < 1.0) {
                        let pk = (1.0 - empty) * trans;
                        let row = row_unpack(w.cell, head);
                        depth += pk * w.t;
                        a0 += pk * row.c0;
                        if (r4 > 1u) {
                            a1 += pk * row.c1;
                        }
                        if (r4 > 2u) {
                            a2 += pk * row.c2;
                        }
                        if (r4 > 3u) {
                            a3 += pk * row.c3;
                        }
                        if (r4 > 4u) {
                            a4 += pk * row.c4;
                        }
                        trans *= empty;
                    }
                }
                if (trans < T_STOP || !walk_next(&w)) {
                    break;
                }
            }
        }
        out_depth[p] = depth + trans * params.far;
        store_chunk(p, 0u, a0);
        store_chunk(p, 1u, a1);
        store_chunk(p, 2u, a2);
        store_chunk(p, 3u, a3);
        store_chunk(p, 4u, a4);
    }
}

// labels::PREVIEW_MIN_MASS, and the word for a black pixel.
const PREVIEW_MIN_MASS: f32 = 0.5;
const NO_PREVIEW: u32 = 0xffffffffu;

// labels::probs_color's choice at pixel p of out_seg: the first most probable non-empty class
// (1..C), where the non-empty classes' probabilities (summed in order, as the host does) reach
// PREVIEW_MIN_MASS; NO_PREVIEW elsewhere.
@compute @workgroup_size(64)
fn preview(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x + gid.y * 65535u * 64u;
    if (p >= params.total_pixels) {
        return;
    }
    let c = CLASSES;
    var mass = 0.0;
    var best = 0u;
    var top = bitcast<f32>(0xff800000u); // -inf
    for (var k = 1u; k < c; k++) {
        let x = out_seg[p * c + k];
        mass += x;
        if (x > top) {
            top = x;
            best = k;
        }
    }
    out_preview[p] = select(best, NO_PREVIEW, mass < PREVIEW_MIN_MASS);
}
