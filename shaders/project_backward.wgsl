// The projection layer's backward pass (forward: project.wgsl; host side:
// src/volume/project.rs; f64 reference: src/volume/project_cpu.rs). For L = sum G D + sum GS . S
// per pixel, with f_k = G d_k + GS . sigma_k (what voxel k would add per unit of P_k) and
// F = sum_k P_k f_k + T G far (the ray's L):
//   dL/dV_k = R_k / V_k - T_k f_k,   R_k = F - sum_{j<=k} P_j f_j   (T_k G far - T_k f_k at the
//             ray's last voxel, where R_k / V_k would divide by a vanishing V_k)
//   dL/ds_v = sigma_v * (W_v - sigma_v . W_v),   W_v = sum over rays of P_k GS
// `backward` walks each ray back to front, where R_k / V_k = T_k Q_{k+1} follows from a
// recursion (at `backward`) in f32; `backward_long`, for grids whose rays outgrow the back walk's
// history of steps, sums F in one walk and the prefix in a second, in f64 (R_k is a difference
// of two sums of the whole ray; with T_{k+1} >= T_STOP, V_k >= T_STOP and the quotient keeps
// f32 accuracy). The softmax's backward runs once per voxel (finish).
//
// No float atomics: sums are 64-bit fixed point (integer adds are associative, so results
// are bit-for-bit reproducible), scaled by a power of two chosen from the largest |G| and |GS|
// (bound) so that no voxel's sum can overflow. (Summing a subgroup's terms first where its
// rays stand on one voxel, or walking its rays in step voxel by voxel, measured slower on
// lavapipe: the shuffles cost more than the atomics they save.)
//
//   bound         - per pixel: max |G| and max |GS| into two words (float bits, atomicMax).
//   backward      - per 4 neighbouring pixels: light walks to the rays' ends side by side
//                   (W's terms, summed across the rays that share a voxel), the walks back
//                   (dL/dV), into the fixed-point sums.
//   backward_long - the same sums from the two forward walks.
//   finish        - per voxel: dL/dV and dL/ds as f32.

//#include pinhole

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> cams: array<Cam, 256>;
@group(0) @binding(2) var rows0: texture_3d<u32>;
@group(0) @binding(11) var rows1: texture_3d<u32>;
@group(0) @binding(12) var rows2: texture_3d<u32>;
@group(0) @binding(3) var<storage, read> grad_depth: array<f32>;
@group(0) @binding(4) var<storage, read> grad_seg: array<f32>;
@group(0) @binding(5) var<storage, read_write> acc_v: array<atomic<i64>>;
@group(0) @binding(6) var<storage, read_write> acc_w: array<atomic<i64>>;
@group(0) @binding(7) var<storage, read_write> bounds: array<atomic<u32>, 2>;
@group(0) @binding(8) var<storage, read_write> grad_v: array<f32>;
@group(0) @binding(9) var<storage, read_write> grad_s: array<f32>;
@group(0) @binding(10) var<storage, read> vol_s: array<f32>;

//#include raywalk

const BOUND_SPAN: u32 = 64u; // pixels per invocation of `bound`

@compute @workgroup_size(64)
fn bound(@builtin(global_invocation_id) gid: vec3<u32>) {
    let first = (gid.x + gid.y * 65535u * 64u) * BOUND_SPAN;
    if (first >= params.total_pixels) {
        return;
    }
    let c = CLASSES;
    var g = 0.0;
    var s = 0.0;
    for (var p = first; p < min(first + BOUND_SPAN, params.total_pixels); p++) {
        g = max(g, abs(grad_depth[p]));
        if (params.has_seg_grad == 1u) {
            for (var k = 0u; k < c; k++) {
                s = max(s, abs(grad_seg[p * c + k]));
            }
        }
    }
    // Non-negative floats order like their bit patterns.
    atomicMax(&bounds[0], bitcast<u32>(g));
    atomicMax(&bounds[1], bitcast<u32>(s));
}

// The fixed-point scale, a power of two: no voxel's sum of |terms| exceeds 2^62 of it.
fn fixed_scale() -> f32 {
    let gm = bitcast<f32>(atomicLoad(&bounds[0]));
    let sm = bitcast<f32>(atomicLoad(&bounds[1]));
    // |dL/dV_k| <= |G| reach + 2 max|GS|; |P_k GS| <= max|GS|; one term per ray and voxel.
    let b = (gm * params.reach + 2.0 * sm) * f32(params.rays_total);
    if (!(b > 0.0)) {
        return 1.0;
    }
    return ldexp(1.0, clamp(62 - i32(ceil(log2(b))), -120, 120));
}

// i64(x * scale) (truncated toward zero) from the float's bits: exponent and mantissa as i32,
// then one 64-bit shift. The same value as the conversion, but made of operations that stay in
// vector lanes (AVX2 has no vector float -> int64 conversion, so lavapipe would run that one
// lane at a time, a dozen times per voxel step).
fn to_fixed(x: f32, scale: f32) -> i64 {
    let b = bitcast<u32>(x * scale);
    let field = (b >> 23u) & 0xffu;
    let e = i32(field) - 150; // |y| = m 2^e
    let m = i64((b & 0x7fffffu) | 0x800000u);
    var r = i64(0);
    if (field != 0u) {
        if (e >= 0) {
            // The scale keeps |y| below 2^62 (e <= 39); the clamp only keeps the shift defined.
            r = m << u32(min(e, 40));
        } else if (e > -24) {
            r = m >> u32(-e);
        }
    }
    return select(r, -r, (b >> 31u) != 0u);
}

// GS of pixel p laid out like row chunk j: element e is class 4j + e - 1 (element 0 of chunk 0
// is V's slot and stays 0, as do the slots past the last class).
fn load_chunk(p: u32, j: u32) -> vec4<f32> {
    let c = CLASSES;
    var g = vec4<f32>(0.0);
    for (var e = 0u; e < 4u; e++) {
        let q = 4u * j + e;
        if (q >= 1u && q <= c) {
            g[e] = grad_seg[p * c + q - 1u];
        }
    }
    return g;
}

// W of voxel v += x, the terms (P_k GS, or several rays' summed) of the classes of row chunk
// j (fixed point; zero terms skipped).
fn add_chunk(v: u32, j: u32, x: vec4<f32>, scale: f32) {
    let c = CLASSES;
    for (var e = 0u; e < 4u; e++) {
        let q = 4u * j + e;
        if (q >= 1u && q <= c && x[e] != 0.0) {
            atomicAdd(&acc_w[v * c + q - 1u], to_fixed(x[e], scale));
        }
    }
}

// Voxels a ray's history holds (the host runs `backward_long` for grids whose rays can visit
// more: no ray visits more than dims.x + dims.y + dims.z - 2).
const HIST_WORDS: u32 = 64u;
const HIST_VOXELS: u32 = HIST_WORDS * 8u;

// f_k of a voxel whose logical row is `r`, entered at camera z `t`.
fn loss_term(r: Row, t: f32, d: Grad) -> f32 {
    let r4 = row_len();
    var f = d.g * t + dot(d.c0, r.c0);
    if (r4 > 1u) { f += dot(d.c1, r.c1); }
    if (r4 > 2u) { f += dot(d.c2, r.c2); }
    if (r4 > 3u) { f += dot(d.c3, r.c3); }
    if (r4 > 4u) { f += dot(d.c4, r.c4); }
    return f;
}

// The same summed in f64 (backward_long).
fn loss_term64(r: Row, t: f32, d: Grad) -> f64 {
    let r4 = row_len();
    var f = f64(d.g) * f64(t) + f64(dot(d.c0, r.c0));
    if (r4 > 1u) { f += f64(dot(d.c1, r.c1)); }
    if (r4 > 2u) { f += f64(dot(d.c2, r.c2)); }
    if (r4 > 3u) { f += f64(dot(d.c3, r.c3)); }
    if (r4 > 4u) { f += f64(dot(d.c4, r.c4)); }
    return f;
}

// A ray's light walk to its end (V only): its walk, T, and the history of steps it writes
// (nibble i = axis of the step into voxel i | 4 if the ray crosses voxel i).
struct Light {
    w: Walk,
    trans: f32,
    t_last: f32, // T entering the last voxel that changed T
    t0: f32,     // where the ray enters the grid
    n: u32,      // voxels visited
    word: u32,   // the history word being filled
    live: bool,
}

fn light_start(p: u32) -> Light {
    var l: Light;
    l.live = false;
    l.trans = 1.0;
    l.t_last = 1.0;
    l.n = 0u;
    l.word = 0u;
    if (p < params.total_pixels) {
        l.w = walk_start(pixel_ray(p));
        l.live = l.w.alive;
        l.t0 = l.w.t;
    }
    return l;
}

// Record the current voxel (crossed or not, its V) and step on: the forward's products and
// stop test, so the walk ends where the forward's does.
fn light_step(l: ptr<function, Light>, hist: ptr<function, array<u32, HIST_WORDS>>,
              empty: f32) {
    var nib = (*l).w.axis;
    if (walk_crosses((*l).w)) {
        nib |= 4u;
        if (empty < 1.0) {
            (*l).t_last = (*l).trans;
            (*l).trans *= empty;
        }
    }
    let n = (*l).n;
    (*l).word |= nib << (4u * (n % 8u));
    if (n % 8u == 7u) {
        (*hist)[n / 8u] = (*l).word;
        (*l).word = 0u;
    }
    (*l).n = n + 1u;
    if ((*l).trans < T_STOP || n + 1u == HIST_VOXELS) {
        (*l).live = false;
    } else {
        var w = (*l).w;
        if (walk_next(&w)) {
            (*l).w = w;
        } else {
            (*l).live = false;
        }
    }
    if (!(*l).live && (*l).n % 8u != 0u) {
        (*hist)[(*l).n / 8u] = (*l).word;
    }
}

// The whole light walk of one ray.
fn light_walk(l: ptr<function, Light>, hist: ptr<function, array<u32, HIST_WORDS>>) {
    loop {
        if (!(*l).live) {
            break;
        }
        light_step(l, hist, crossed_v(*l, true));
    }
}

// GS of pixel p laid out like a row (load_chunk), all chunks.
struct Grad {
    g: f32,
    c0: vec4<f32>,
    c1: vec4<f32>,
    c2: vec4<f32>,
    c3: vec4<f32>,
    c4: vec4<f32>,
}

fn grad_of(p: u32, seg: bool) -> Grad {
    var d: Grad;
    if (p < params.total_pixels) {
        d.g = grad_depth[p];
        if (seg) {
            d.c0 = load_chunk(p, 0u);
            d.c1 = load_chunk(p, 1u);
            d.c2 = load_chunk(p, 2u);
            d.c3 = load_chunk(p, 3u);
            d.c4 = load_chunk(p, 4u);
        }
    }
    return d;
}

// W of voxel v += the sum over the bundle's rays of P GS (p: each ray's P).
fn add_w(v: u32, a: Grad, b: Grad, c: Grad, d: Grad, p: vec4<f32>, scale: f32) {
    let r4 = row_len();
    add_chunk(v, 0u, p.x * a.c0 + p.y * b.c0 + p.z * c.c0 + p.w * d.c0, scale);
    if (r4 > 1u) {
        add_chunk(v, 1u, p.x * a.c1 + p.y * b.c1 + p.z * c.c1 + p.w * d.c1, scale);
    }
    if (r4 > 2u) {
        add_chunk(v, 2u, p.x * a.c2 + p.y * b.c2 + p.z * c.c2 + p.w * d.c2, scale);
    }
    if (r4 > 3u) {
        add_chunk(v, 3u, p.x * a.c3 + p.y * b.c3 + p.z * c.c3 + p.w * d.c3, scale);
    }
    if (r4 > 4u) {
        add_chunk(v, 4u, p.x * a.c4 + p.y * b.c4 + p.z * c.c4 + p.w * d.c4, scale);
    }
}

// Whether the ray is live and stands in voxel `v` (it steps on this round).
fn at_voxel(l: Light, v: u32) -> bool {
    return l.live && u32(l.w.index) == v;
}

// V of the ray's voxel where it crosses it (1 where it only touches it: adds nothing).
fn crossed_v(l: Light, here: bool) -> f32 {
    var e = 1.0;
    if (here && walk_crosses(l.w)) {
        e = row_v(l.w.cell);
    }
    return e;
}

// The nearest voxel so far: where a ray enters it, and its index.
struct Nearest {
    t: f32,
    v: u32,
}

// The nearer of a ray's voxel and the best so far (ties to the earlier ray).
fn nearer(l: Light, best: Nearest) -> Nearest {
    if (l.live && l.w.t < best.t) {
        return Nearest(l.w.t, u32(l.w.index));
    }
    return best;
}

// The walk back from a light walk's end: dL/dV_k = T_k (Q_{k+1} - f_k) into the sums.
fn walk_back_ray(l: Light, hist: ptr<function, array<u32, HIST_WORDS>>, d: Grad, scale: f32) {
    let n = l.n;
    if (n == 0u) {
        return;
    }
    var w = l.w;
    var q = d.g * params.far;
    var t_after = l.trans;
    var last = true;
    var i = n;
    var word = (*hist)[(n - 1u) / 8u];
    loop {
        i -= 1u;
        if (i % 8u == 7u) {
            word = (*hist)[i / 8u];
        }
        let nib = (word >> (4u * (i % 8u))) & 15u;
        let a = nib & 3u;
        if ((nib & 4u) != 0u) {
            // The entry depth: the walk's own t at the last voxel visited, where the ray
            // enters the grid at voxel 0, else the stepped axis's t_max less its delta.
            let t = select(select(w.t_max[a] - w.t_delta[a], l.t0, i == 0u), w.t, i + 1u == n);
            let v = u32(w.index);
            let head = row_head(w.cell);
            let empty = bitcast<f32>(head.x);
            let f = loss_term(row_unpack(w.cell, head), t, d);
            var tk = t_after;
            if (empty < 1.0) {
                tk = select(t_after / empty, l.t_last, last);
                last = false;
            }
            atomicAdd(&acc_v[v], to_fixed(tk * (q - f), scale));
            q = (1.0 - empty) * f + empty * q;
            t_after = tk;
        }
        if (i == 0u) {
            break;
        }
        walk_back(&w, a);
    }
}

// Per 4 neighbouring pixels of a row, the rays' light walks side by side in the order of
// depth, then each ray's walk back, in f32. With Q_k the ray's loss behind the entry of voxel
// k per unit of T_k (Q = G far past the last voxel, Q_k = (1 - V_k) f_k + V_k Q_{k+1}, a
// convex combination: no cancellation), dL/dV_k = T_k (Q_{k+1} - f_k), the suffix form above
// without F. The light walks read only V (the forward's products and stop test) and keep the
// axis of each step and whether the ray crosses the voxel; the walk back undoes those steps
// exactly, reads the rows, and gets T_k = T_{k+1} / V_k (at the last voxel that changed T, its
// T from the light walk: no division by a vanishing V). W's terms P_k GS are added during
// the light walks, one voxel per round: the nearest ray's, with the terms of every ray of the
// four that stands in it summed first (one fixed-point add per class for them all), and
// those rays step on. (Neighbouring rays cross mostly the same voxels: per-class adds are
// what the backward spends most on.)
@compute @workgroup_size(64)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let seg = params.has_seg_grad == 1u;
    let scale = fixed_scale();
    let p = (wid.x + wid.y * 65535u) * 64u * RPI + RPI * lid;
    if (p >= params.total_pixels) {
        return;
    }
    var l0 = light_start(p);
    var l1 = light_start(p + 1u);
    var l2 = light_start(p + 2u);
    var l3 = light_start(p + 3u);
    let d0 = grad_of(p, seg);
    let d1 = grad_of(p + 1u, seg);
    let d2 = grad_of(p + 2u, seg);
    let d3 = grad_of(p + 3u, seg);
    var h0: array<u32, HIST_WORDS>;
    var h1: array<u32, HIST_WORDS>;
    var h2: array<u32, HIST_WORDS>;
    var h3: array<u32, HIST_WORDS>;
    // Without class gradients (no W) each ray walks out alone; with them, side by side.
    if (!seg) {
        light_walk(&l0, &h0);
        light_walk(&l1, &h1);
        light_walk(&l2, &h2);
        light_walk(&l3, &h3);
    }
    loop {
        if (!(l0.live || l1.live || l2.live || l3.live)) {
            break;
        }
        let v = nearer(l3, nearer(l2, nearer(l1, nearer(l0, Nearest(3.4e38, 0u))))).v;
        let m = vec4<bool>(at_voxel(l0, v), at_voxel(l1, v), at_voxel(l2, v), at_voxel(l3, v));
        let e = vec4<f32>(crossed_v(l0, m.x), crossed_v(l1, m.y), crossed_v(l2, m.z),
                          crossed_v(l3, m.w));
        let pk = (vec4<f32>(1.0) - e) * vec4<f32>(l0.trans, l1.trans, l2.trans, l3.trans);
        if (any(pk != vec4<f32>(0.0))) {
            add_w(v, d0, d1, d2, d3, pk, scale);
        }
        if (m.x) { light_step(&l0, &h0, e.x); }
        if (m.y) { light_step(&l1, &h1, e.y); }
        if (m.z) { light_step(&l2, &h2, e.z); }
        if (m.w) { light_step(&l3, &h3, e.w); }
    }
    walk_back_ray(l0, &h0, d0, scale);
    walk_back_ray(l1, &h1, d1, scale);
    walk_back_ray(l2, &h2, d2, scale);
    walk_back_ray(l3, &h3, d3, scale);
}

// The two-walk form for grids whose rays could outgrow the history: one walk sums F, a second
// the prefix, in f64 (R_k = F - prefix is a difference of two sums of the whole ray).
@compute @workgroup_size(64)
fn backward_long(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r4 = row_len();
    let seg = params.has_seg_grad == 1u;
    let scale = fixed_scale();
    for (var r = 0u; r < RPI; r++) {
        let p = pixel_index(wid, lid, r);
        var w: Walk;
        w.alive = false;
        if (p < params.total_pixels) {
            w = walk_start(pixel_ray(p));
        }
        let d = grad_of(p, seg);
        let gfar = f64(d.g) * f64(params.far);
        // First walk: F.
        var total = f64(0.0);
        var trans = 1.0;
        var w1 = w;
        if (w1.alive) {
            loop {
                if (walk_crosses(w1)) {
                    let head = row_head(w1.cell);
                    let empty = bitcast<f32>(head.x);
                    if (empty < 1.0) {
                        let f = loss_term64(row_unpack(w1.cell, head), w1.t, d);
                        total += f64((1.0 - empty) * trans) * f;
                        trans *= empty;
                    }
                }
                if (trans < T_STOP || !walk_next(&w1)) {
                    break;
                }
            }
        }
        total += f64(trans) * gfar;
        // Second walk: the prefix and the terms.
        var prefix = f64(0.0);
        trans = 1.0;
        var walking = w.alive && walk_to_crossing(&w);
        loop {
            if (!walking) {
                break;
            }
            let v = u32(w.index);
            let head = row_head(w.cell);
            let empty = bitcast<f32>(head.x);
            let f = loss_term64(row_unpack(w.cell, head), w.t, d);
            let pk = (1.0 - empty) * trans;
            if (empty < 1.0) {
                prefix += f64(pk) * f;
            }
            let next = trans * empty;
            let last = next < T_STOP;
            var suffix: f64;
            if (last) {
                suffix = f64(trans) * gfar;
            } else {
                suffix = (total - prefix) / f64(empty);
            }
            let dv = f32(suffix - f64(trans) * f);
            atomicAdd(&acc_v[v], to_fixed(dv, scale));
            if (seg && pk != 0.0) {
                add_chunk(v, 0u, pk * d.c0, scale);
                if (r4 > 1u) { add_chunk(v, 1u, pk * d.c1, scale); }
                if (r4 > 2u) { add_chunk(v, 2u, pk * d.c2, scale); }
                if (r4 > 3u) { add_chunk(v, 3u, pk * d.c3, scale); }
                if (r4 > 4u) { add_chunk(v, 4u, pk * d.c4, scale); }
            }
            trans = next;
            walking = !last && walk_next(&w) && walk_to_crossing(&w);
        }
    }
}

@compute @workgroup_size(64)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = params.dims.x * params.dims.y * params.dims.z;
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= n) {
        return;
    }
    let inv = 1.0 / f64(fixed_scale());
    grad_v[i] = f32(f64(atomicLoad(&acc_v[i])) * inv);
    let c = CLASSES;
    if (params.has_seg_grad == 0u) {
        for (var k = 0u; k < c; k++) {
            grad_s[i * c + k] = 0.0;
        }
        return;
    }
    // The softmax's Jacobian at the f32 probabilities of the logits (not the rows' 16-bit
    // ones: W does not depend on sigma, so dL/ds stays exact to the f64 reference).
    let sm = softmax_of(i);
    var sigma: array<f32, MAX_C>;
    var g: array<f32, MAX_C>;
    var dot_sw = 0.0;
    for (var k = 0u; k < MAX_C; k++) {
        if (k < c) {
            sigma[k] = sm.e[k] / sm.z;
            g[k] = f32(f64(atomicLoad(&acc_w[i * c + k])) * inv);
            dot_sw += sigma[k] * g[k];
        }
    }
    for (var k = 0u; k < MAX_C; k++) {
        if (k < c) {
            grad_s[i * c + k] = sigma[k] * (g[k] - dot_sw);
        }
    }
}
