// The differentiable projection layer (host side: src/volume/project.rs, f64 reference:
// src/volume/project_cpu.rs). One ray per pixel centre through a volume of empty
// probabilities V (X,Y,Z) and class logits s (X,Y,Z,C), Amanatides-Woo traversal over the
// voxels crossed with non-zero length; d_k is the camera z where the ray enters voxel k.
//   P_k = (1 - V_k) prod_{j<k} V_j,  D = sum_k P_k d_k + prod_k V_k * far,  S = sum_k P_k softmax(s_k)
//
//   softmax_volume - per voxel: sigma = softmax(s) (shared by every ray).
//   forward        - per pixel of every camera: D and S.
//   backward       - per pixel: dL/dV and dL/ds for L = sum G D + sum GS S, by the reverse
//                    recursion A_{k-1} = (1-V_k) d_k + V_k A_k (A_N = far), E likewise for S:
//                    dL/dV_k = T_k (G (A_k - d_k) + GS . (E_k - sigma_k)); voxels shared by
//                    rays accumulate through compare-exchange float adds.

const MAX_STEPS: u32 = 256u;
const MAX_C: u32 = 16u;
const RPI: u32 = 4u; // rays per invocation
// A ray stops once its transmittance falls below this (what lies behind changes D and S by
// less than T_STOP * far).
const T_STOP: f32 = 1e-7;

struct Params {
    origin: vec3<f32>,
    voxel: f32,
    dims: vec3<u32>,
    channels: u32,
    far: f32,
    num_cameras: u32,
    total_pixels: u32,
    has_seg_grad: u32,
}

//#include pinhole

struct Cam {
    cam: Pinhole,       // world_from_camera: rotation | position
    offset: u32,        // first pixel of this camera in the outputs
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> cams: array<Cam, 256>;
@group(0) @binding(2) var<storage, read> vol_v: array<f32>;
@group(0) @binding(3) var<storage, read> vol_s: array<f32>;
@group(0) @binding(4) var<storage, read_write> sigma: array<f32>;
@group(0) @binding(5) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(6) var<storage, read_write> out_seg: array<f32>;
@group(0) @binding(7) var<storage, read> grad_depth: array<f32>;
@group(0) @binding(8) var<storage, read> grad_seg: array<f32>;
@group(0) @binding(9) var<storage, read_write> grad_v: array<atomic<u32>>;
@group(0) @binding(10) var<storage, read_write> grad_s: array<atomic<u32>>;
@group(0) @binding(11) var<storage, read> sigma_in: array<f32>;

@compute @workgroup_size(64)
fn softmax_volume(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = params.dims.x * params.dims.y * params.dims.z;
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= n) {
        return;
    }
    let c = params.channels;
    var m = -3.4e38;
    for (var k = 0u; k < c; k++) {
        m = max(m, vol_s[i * c + k]);
    }
    var sum = 0.0;
    for (var k = 0u; k < c; k++) {
        let e = exp(vol_s[i * c + k] - m);
        sigma[i * c + k] = e;
        sum += e;
    }
    for (var k = 0u; k < c; k++) {
        sigma[i * c + k] = sigma[i * c + k] / sum;
    }
}

// The ray of pixel p: which camera, origin and direction (scaled so t = camera z).
struct Ray {
    origin: vec3<f32>,
    dir: vec3<f32>,
}

fn camera_of(p: u32) -> u32 {
    var lo = 0u;
    var hi = params.num_cameras - 1u;
    while (lo < hi) {
        let mid = (lo + hi + 1u) / 2u;
        if (cams[mid].offset <= p) {
            lo = mid;
        } else {
            hi = mid - 1u;
        }
    }
    return lo;
}

fn pixel_ray(p: u32) -> Ray {
    let c = cams[camera_of(p)];
    let local = p - c.offset;
    let d = pinhole_pixel_dir(c.cam, local % c.cam.width, local / c.cam.width);
    return Ray(vec3<f32>(c.cam.m0.w, c.cam.m1.w, c.cam.m2.w), pinhole_rotate(c.cam, d));
}

// Amanatides-Woo state.
struct Walk {
    cell: vec3<i32>,
    step: vec3<i32>,
    t_max: vec3<f32>,
    t_delta: vec3<f32>,
    t: f32,
    alive: bool,
}

fn walk_start(r: Ray) -> Walk {
    var w: Walk;
    w.alive = false;
    let lo = params.origin;
    let hi = params.origin + vec3<f32>(params.dims) * params.voxel;
    let inv = 1.0 / r.dir;
    let ta = (lo - r.origin) * inv;
    let tb = (hi - r.origin) * inv;
    let tn = min(ta, tb);
    let tf = max(ta, tb);
    let t_enter = max(max(tn.x, tn.y), max(tn.z, 0.0));
    let t_exit = min(tf.x, min(tf.y, tf.z));
    if (!(t_enter < t_exit)) {
        return w;
    }
    let p = r.origin + r.dir * t_enter;
    let dims = vec3<i32>(params.dims);
    w.cell = clamp(vec3<i32>(floor((p - lo) / params.voxel)), vec3<i32>(0), dims - vec3<i32>(1));
    w.t = t_enter;
    for (var a = 0; a < 3; a++) {
        if (r.dir[a] > 0.0) {
            w.step[a] = 1;
            w.t_max[a] = (lo[a] + f32(w.cell[a] + 1) * params.voxel - r.origin[a]) * inv[a];
            w.t_delta[a] = params.voxel * inv[a];
        } else if (r.dir[a] < 0.0) {
            w.step[a] = -1;
            w.t_max[a] = (lo[a] + f32(w.cell[a]) * params.voxel - r.origin[a]) * inv[a];
            w.t_delta[a] = -params.voxel * inv[a];
        } else {
            w.step[a] = 0;
            w.t_max[a] = 3.4e38;
            w.t_delta[a] = 3.4e38;
        }
    }
    w.alive = true;
    return w;
}

fn cell_index(c: vec3<i32>) -> u32 {
    return (u32(c.x) * params.dims.y + u32(c.y)) * params.dims.z + u32(c.z);
}

// Move past the current voxel; returns false once the ray has left the grid.
fn walk_next(w: ptr<function, Walk>) -> bool {
    var a = 0;
    if ((*w).t_max.y < (*w).t_max[a]) {
        a = 1;
    }
    if ((*w).t_max.z < (*w).t_max[a]) {
        a = 2;
    }
    (*w).t = (*w).t_max[a];
    (*w).cell[a] += (*w).step[a];
    (*w).t_max[a] += (*w).t_delta[a];
    let c = (*w).cell[a];
    return c >= 0 && c < i32(params.dims[a]);
}

// Whether the current voxel has a non-zero length along the ray (a ray grazing an edge or
// starting on a face touches voxels it does not cross; those do not count).
fn walk_crosses(w: Walk) -> bool {
    return min(w.t_max.x, min(w.t_max.y, w.t_max.z)) > w.t;
}

fn pixel_index(wid: vec3<u32>, lid: u32, r: u32) -> u32 {
    return (wid.x + wid.y * 65535u) * 64u * RPI + r * 64u + lid;
}

@compute @workgroup_size(64)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let c = params.channels;
    for (var r = 0u; r < RPI; r++) {
        let p = pixel_index(wid, lid, r);
        if (p >= params.total_pixels) {
            return;
        }
        var seg: array<f32, MAX_C>;
        var depth = 0.0;
        var trans = 1.0;
        var w = walk_start(pixel_ray(p));
        if (w.alive) {
            loop {
                if (walk_crosses(w)) {
                    let v = cell_index(w.cell);
                    let empty = vol_v[v];
                    let pk = (1.0 - empty) * trans;
                    depth += pk * w.t;
                    for (var k = 0u; k < c; k++) {
                        seg[k] += pk * sigma_in[v * c + k];
                    }
                    trans *= empty;
                }
                if (trans < T_STOP || !walk_next(&w)) {
                    break;
                }
            }
        }
        out_depth[p] = depth + trans * params.far;
        for (var k = 0u; k < c; k++) {
            out_seg[p * c + k] = seg[k];
        }
    }
}

fn add_f32(buf: u32, i: u32, v: f32) {
    if (v == 0.0) {
        return;
    }
    if (buf == 0u) {
        var old = atomicLoad(&grad_v[i]);
        loop {
            let r = atomicCompareExchangeWeak(&grad_v[i], old, bitcast<u32>(bitcast<f32>(old) + v));
            if (r.exchanged) {
                break;
            }
            old = r.old_value;
        }
    } else {
        var old = atomicLoad(&grad_s[i]);
        loop {
            let r = atomicCompareExchangeWeak(&grad_s[i], old, bitcast<u32>(bitcast<f32>(old) + v));
            if (r.exchanged) {
                break;
            }
            old = r.old_value;
        }
    }
}

@compute @workgroup_size(64)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let c = params.channels;
    for (var r = 0u; r < RPI; r++) {
        let p = pixel_index(wid, lid, r);
        if (p >= params.total_pixels) {
            return;
        }
        var w = walk_start(pixel_ray(p));
        if (!w.alive) {
            continue;
        }
        // Forward walk: voxel, entry depth and transmittance before it.
        var cells: array<u32, MAX_STEPS>;
        var ds: array<f32, MAX_STEPS>;
        var ts: array<f32, MAX_STEPS>;
        var n = 0u;
        var trans = 1.0;
        loop {
            if (walk_crosses(w)) {
                let v = cell_index(w.cell);
                cells[n] = v;
                ds[n] = w.t;
                ts[n] = trans;
                trans *= vol_v[v];
                n++;
            }
            if (n >= MAX_STEPS || trans < T_STOP || !walk_next(&w)) {
                break;
            }
        }
        let g = grad_depth[p];
        var gs: array<f32, MAX_C>;
        var e: array<f32, MAX_C>;
        let seg_grad = params.has_seg_grad == 1u;
        if (seg_grad) {
            for (var k = 0u; k < c; k++) {
                gs[k] = grad_seg[p * c + k];
            }
        }
        var a = params.far;
        for (var q = n; q > 0u; q--) {
            let i = q - 1u;
            let v = cells[i];
            let empty = vol_v[v];
            let tk = ts[i];
            var dv = g * (a - ds[i]);
            if (seg_grad) {
                let pk = (1.0 - empty) * tk;
                var dot_sg = 0.0;
                for (var k = 0u; k < c; k++) {
                    let s = sigma_in[v * c + k];
                    dv += gs[k] * (e[k] - s);
                    dot_sg += s * gs[k];
                }
                for (var k = 0u; k < c; k++) {
                    let s = sigma_in[v * c + k];
                    add_f32(1u, v * c + k, pk * s * (gs[k] - dot_sg));
                    e[k] = (1.0 - empty) * s + empty * e[k];
                }
            }
            add_f32(0u, v, tk * dv);
            a = (1.0 - empty) * ds[i] + empty * a;
        }
    }
}
