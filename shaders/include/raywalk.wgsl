// The projection layer's rays and their walk through the grid, shared by its forward
// (project.wgsl) and backward (project_backward.wgsl) families. The including family declares
// `params` (of type Params) and `cams` (array of Cam) and includes pinhole first. One ray per pixel centre, scaled so that t is camera z; Amanatides-Woo over the voxels
// crossed with non-zero length, all in registers: the axis to step is chosen with selects and
// the voxel's linear index is carried along, so a step is a few vector operations.

const RPI: u32 = 4u; // rays per invocation
// A ray stops once its transmittance falls below this (what lies behind changes D and S by
// less than T_STOP * far).
const T_STOP: f32 = 1e-7;

// The number of classes C, a pipeline constant: the host builds every projection kernel for
// the C it is given, so the per-class loops and the row's length below are constants to the
// driver's compiler (their branches vanish; on lavapipe the forward runs 15% fewer
// instructions than with C read from the parameter block).
override CLASSES: u32;

// The layer's parameter block (host side: volume::project::Params).
struct Params {
    origin: vec3<f32>,
    voxel: f32,
    dims: vec3<u32>,
    _p2: u32,
    far: f32,
    num_cameras: u32,
    total_pixels: u32,
    has_seg_grad: u32,
    reach: f32,         // backward: no |d_k - A_k| exceeds this (m)
    rays_total: u32,    // backward: rays of every dispatch adding into the sums
    _p0: u32,
    _p1: u32,
}

// Pixel of ray r (of RPI) of invocation lid in workgroup wid: a subgroup's lanes are
// neighbouring pixels of one row.
fn pixel_index(wid: vec3<u32>, lid: u32, r: u32) -> u32 {
    return (wid.x + wid.y * 65535u) * 64u * RPI + r * 64u + lid;
}

struct Cam {
    cam: Pinhole,       // world_from_camera: rotation | position
    offset: u32,        // first pixel of this camera in the outputs
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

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

struct Walk {
    cell: vec3<i32>,
    step: vec3<i32>,
    t_max: vec3<f32>,
    t_delta: vec3<f32>,
    dindex: vec3<i32>,  // change of the linear index for a step along each axis
    index: i32,         // linear index of `cell`
    t: f32,             // camera z where the ray enters `cell`
    axis: u32,          // the axis of the last step (0, 1, 2; the forward never reads it)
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
    let stride = vec3<i32>(dims.y * dims.z, dims.z, 1);
    w.dindex = w.step * stride;
    w.index = dot(w.cell, stride);
    w.axis = 0u;
    w.alive = true;
    return w;
}

// Move past the current voxel (ties go to x, then y, as in the CPU reference); false once the
// ray has left the grid.
fn walk_next(w: ptr<function, Walk>) -> bool {
    let tm = (*w).t_max;
    let sy = tm.y < tm.x;
    let m = select(tm.x, tm.y, sy);
    let sz = tm.z < m;
    let axis = vec3<bool>(!sy && !sz, sy && !sz, sz);
    (*w).axis = select(select(0u, 1u, sy), 2u, sz);
    (*w).t = select(m, tm.z, sz);
    (*w).cell += select(vec3<i32>(0), (*w).step, axis);
    (*w).t_max += select(vec3<f32>(0.0), (*w).t_delta, axis);
    (*w).index += dot(select(vec3<i32>(0), (*w).dindex, axis), vec3<i32>(1));
    return all((*w).cell >= vec3<i32>(0)) && all((*w).cell < vec3<i32>(params.dims));
}

// Whether the current voxel has a non-zero length along the ray (a ray grazing an edge or
// starting on a face touches voxels it does not cross; those do not count).
fn walk_crosses(w: Walk) -> bool {
    return min(w.t_max.x, min(w.t_max.y, w.t_max.z)) > w.t;
}

// Undo the step along `axis` (the backward's reverse walk; t is left to the caller).
fn walk_back(w: ptr<function, Walk>, axis: u32) {
    let m = vec3<u32>(0u, 1u, 2u) == vec3<u32>(axis);
    (*w).cell -= select(vec3<i32>(0), (*w).step, m);
    (*w).t_max -= select(vec3<f32>(0.0), (*w).t_delta, m);
    (*w).index -= dot(select(vec3<i32>(0), (*w).dindex, m), vec3<i32>(1));
}

// The first voxel from the current one on that the ray crosses; false if it leaves first.
fn walk_to_crossing(w: ptr<function, Walk>) -> bool {
    var inside = true;
    loop {
        if (walk_crosses(*w)) {
            break;
        }
        if (!walk_next(w)) {
            inside = false;
            break;
        }
    }
    return inside;
}

// The packed volume (pack_volume in project.wgsl): per voxel row_vec4s() vec4<u32>s of words,
// V's f32 bits, then the class probabilities as 16-bit fixed point two to a word (the lower
// half first; unpack2x16unorm), zero past the last class. A ray step reads half the words a
// row of f32 would take. Read as the logical row (V, sigma_0 .. sigma_{C-1}, 0 ..) of
// row_len() vec4s. The rows are read from three 3D textures (rgba32uint, texel (z, y, x) of
// voxel (x, y, z)): rows0 holds each voxel's first vec4, rows1 and rows2 the second and third
// (1x1x1 placeholders where the row is shorter), declared by the including family. lavapipe
// fetches a texel of every lane as one 16-byte load, where a storage buffer's vec4 costs a
// bounds-checked scalar load per lane and word.
fn row_len() -> u32 {
    return (CLASSES + 4u) / 4u;
}

fn row_vec4s() -> u32 {
    let words = 1u + (CLASSES + 1u) / 2u;
    return (words + 3u) / 4u;
}

// The first vec4 of words (V, sigma_0..5) of the voxel at `cell`.
fn row_head(cell: vec3<i32>) -> vec4<u32> {
    return textureLoad(rows0, cell.zyx, 0);
}

// V of the voxel at `cell`.
fn row_v(cell: vec3<i32>) -> f32 {
    return bitcast<f32>(row_head(cell).x);
}

// The logical row (row_len() vec4s; chunk j holds elements 4j .. 4j+3: V, then the classes).
struct Row {
    c0: vec4<f32>,
    c1: vec4<f32>,
    c2: vec4<f32>,
    c3: vec4<f32>,
    c4: vec4<f32>,
}

// The logical row of the voxel at `cell` from its first vec4 `h` (row_head) and the rest of
// its words.
fn row_unpack(cell: vec3<i32>, h: vec4<u32>) -> Row {
    let n4 = row_vec4s();
    var w1 = vec4<u32>(0u);
    var w2 = vec4<u32>(0u);
    if (n4 > 1u) {
        w1 = textureLoad(rows1, cell.zyx, 0);
    }
    if (n4 > 2u) {
        w2 = textureLoad(rows2, cell.zyx, 0);
    }
    let s01 = unpack2x16unorm(h.y);
    let s23 = unpack2x16unorm(h.z);
    let s45 = unpack2x16unorm(h.w);
    let s67 = unpack2x16unorm(w1.x);
    let s89 = unpack2x16unorm(w1.y);
    let s1011 = unpack2x16unorm(w1.z);
    let s1213 = unpack2x16unorm(w1.w);
    let s1415 = unpack2x16unorm(w2.x);
    var r: Row;
    r.c0 = vec4<f32>(bitcast<f32>(h.x), s01.x, s01.y, s23.x);
    r.c1 = vec4<f32>(s23.y, s45.x, s45.y, s67.x);
    r.c2 = vec4<f32>(s67.y, s89.x, s89.y, s1011.x);
    r.c3 = vec4<f32>(s1011.y, s1213.x, s1213.y, s1415.x);
    r.c4 = vec4<f32>(s1415.y, 0.0, 0.0, 0.0);
    return r;
}

// The most classes a row holds (host side: volume::project::MAX_C). Per-class loops run to
// this constant so that they unroll and their arrays stay in registers.
const MAX_C: u32 = 16u;

// Voxel i's softmax over its logits `vol_s` (X,Y,Z,C; declared by the including family, as
// pack_volume and the backward's finish read them), each logit read once and each exp taken
// once: e_k = exp(s_k - max_j s_j) (zero past the last class) and z = sum_k e_k, so that
// sigma_k = e_k / z.
struct Softmax {
    e: array<f32, MAX_C>,
    z: f32,
}

fn softmax_of(i: u32) -> Softmax {
    let c = CLASSES;
    var sm: Softmax;
    var m = -3.4e38;
    for (var k = 0u; k < MAX_C; k++) {
        if (k < c) {
            sm.e[k] = vol_s[i * c + k];
            m = max(m, sm.e[k]);
        }
    }
    for (var k = 0u; k < MAX_C; k++) {
        sm.e[k] = select(0.0, exp(sm.e[k] - m), k < c);
        sm.z += sm.e[k];
    }
    return sm;
}
