// The projection layer's backward pass (forward: project.wgsl; host side:
// src/volume/project.rs; f64 reference: src/volume/project_cpu.rs). For L = sum G D + sum GS . S
// per pixel, with f_k = G d_k + GS . sigma_k (what voxel k would add per unit of P_k) and
// F = sum_k P_k f_k + T G far (the ray's L):
//   dL/dV_k = R_k / V_k - T_k f_k,   R_k = F - sum_{j<=k} P_j f_j   (T_k G far - T_k f_k at the
//             ray's last voxel, where R_k / V_k would divide by a vanishing V_k)
//   dL/ds_v = sigma_v * (W_v - sigma_v . W_v),   W_v = sum over rays of P_k GS
// so a ray needs no stored history: one walk accumulates F, a second walk the prefix, in f64
// (R_k is a difference of two sums of the whole ray; with T_{k+1} >= T_STOP, V_k >= T_STOP and
// the quotient keeps f32 accuracy). The softmax's backward runs once per voxel (finish).
//
// No float atomics: sums are 64-bit fixed point (integer adds are associative, so results
// are bit-for-bit reproducible), scaled by a power of two chosen from the largest |G| and |GS|
// (bound) so that no voxel's sum can overflow. (Summing a subgroup's terms first where its
// rays stand on one voxel, or walking its rays in step voxel by voxel, measured slower on
// lavapipe: the shuffles cost more than the atomics they save.)
//
//   bound    - per pixel: max |G| and max |GS| into two words (float bits, atomicMax).
//   backward - per pixel: the two walks and the fixed-point sums of dL/dV and W.
//   finish   - per voxel: dL/dV and dL/ds as f32.

//#include pinhole

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> cams: array<Cam, 256>;
@group(0) @binding(2) var<storage, read> rows: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> grad_depth: array<f32>;
@group(0) @binding(4) var<storage, read> grad_seg: array<f32>;
@group(0) @binding(5) var<storage, read_write> acc_v: array<atomic<i64>>;
@group(0) @binding(6) var<storage, read_write> acc_w: array<atomic<i64>>;
@group(0) @binding(7) var<storage, read_write> bounds: array<atomic<u32>, 2>;
@group(0) @binding(8) var<storage, read_write> grad_v: array<f32>;
@group(0) @binding(9) var<storage, read_write> grad_s: array<f32>;

//#include raywalk

const BOUND_SPAN: u32 = 64u; // pixels per invocation of `bound`

@compute @workgroup_size(64)
fn bound(@builtin(global_invocation_id) gid: vec3<u32>) {
    let first = (gid.x + gid.y * 65535u * 64u) * BOUND_SPAN;
    if (first >= params.total_pixels) {
        return;
    }
    let c = params.channels;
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
    let c = params.channels;
    var g = vec4<f32>(0.0);
    for (var e = 0u; e < 4u; e++) {
        let q = 4u * j + e;
        if (q >= 1u && q <= c) {
            g[e] = grad_seg[p * c + q - 1u];
        }
    }
    return g;
}

// W of voxel v += P_k GS for the classes of row chunk j (fixed point; zero terms skipped).
fn add_chunk(v: u32, j: u32, g: vec4<f32>, pk: f32, scale: f32) {
    let c = params.channels;
    for (var e = 0u; e < 4u; e++) {
        let q = 4u * j + e;
        if (q >= 1u && q <= c && g[e] != 0.0) {
            atomicAdd(&acc_w[v * c + q - 1u], to_fixed(pk * g[e], scale));
        }
    }
}

@compute @workgroup_size(64)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r4 = row_len();
    let c = params.channels;
    let seg = params.has_seg_grad == 1u;
    let scale = fixed_scale();
    for (var r = 0u; r < RPI; r++) {
        let p = pixel_index(wid, lid, r);
        var w: Walk;
        w.alive = false;
        var g = 0.0;
        // GS laid out like a row: element 0 (V's slot) stays 0.
        var g0 = vec4<f32>(0.0);
        var g1 = vec4<f32>(0.0);
        var g2 = vec4<f32>(0.0);
        var g3 = vec4<f32>(0.0);
        var g4 = vec4<f32>(0.0);
        if (p < params.total_pixels) {
            w = walk_start(pixel_ray(p));
            g = grad_depth[p];
            if (seg) {
                g0 = load_chunk(p, 0u);
                g1 = load_chunk(p, 1u);
                g2 = load_chunk(p, 2u);
                g3 = load_chunk(p, 3u);
                g4 = load_chunk(p, 4u);
            }
        }
        let gfar = f64(g) * f64(params.far);
        // First walk: F.
        var total = f64(0.0);
        var trans = 1.0;
        var w1 = w;
        if (w1.alive) {
            loop {
                if (walk_crosses(w1)) {
                    let base = u32(w1.index) * r4;
                    let r0 = rows[base];
                    let empty = r0.x;
                    if (empty < 1.0) {
                        var f = f64(g) * f64(w1.t) + f64(dot(g0, r0));
                        if (r4 > 1u) { f += f64(dot(g1, rows[base + 1u])); }
                        if (r4 > 2u) { f += f64(dot(g2, rows[base + 2u])); }
                        if (r4 > 3u) { f += f64(dot(g3, rows[base + 3u])); }
                        if (r4 > 4u) { f += f64(dot(g4, rows[base + 4u])); }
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
            let base = v * r4;
            let r0 = rows[base];
            let empty = r0.x;
            var f = f64(g) * f64(w.t) + f64(dot(g0, r0));
            if (r4 > 1u) { f += f64(dot(g1, rows[base + 1u])); }
            if (r4 > 2u) { f += f64(dot(g2, rows[base + 2u])); }
            if (r4 > 3u) { f += f64(dot(g3, rows[base + 3u])); }
            if (r4 > 4u) { f += f64(dot(g4, rows[base + 4u])); }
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
                add_chunk(v, 0u, g0, pk, scale);
                if (r4 > 1u) { add_chunk(v, 1u, g1, pk, scale); }
                if (r4 > 2u) { add_chunk(v, 2u, g2, pk, scale); }
                if (r4 > 3u) { add_chunk(v, 3u, g3, pk, scale); }
                if (r4 > 4u) { add_chunk(v, 4u, g4, pk, scale); }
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
    let c = params.channels;
    let r4 = row_len();
    if (params.has_seg_grad == 0u) {
        for (var k = 0u; k < c; k++) {
            grad_s[i * c + k] = 0.0;
        }
        return;
    }
    var dot_sw = 0.0;
    for (var k = 0u; k < c; k++) {
        let q = k + 1u;
        let sigma = rows[i * r4 + q / 4u][q % 4u];
        dot_sw += sigma * f32(f64(atomicLoad(&acc_w[i * c + k])) * inv);
    }
    for (var k = 0u; k < c; k++) {
        let q = k + 1u;
        let sigma = rows[i * r4 + q / 4u][q % 4u];
        grad_s[i * c + k] = sigma * (f32(f64(atomicLoad(&acc_w[i * c + k])) * inv) - dot_sw);
    }
}
