// Non-learned, volume-guided inpainting of one step view (host side: GuidedInpaint in src/complete/stages.rs).
// Inputs per pixel: the splatted depth (0 = hole) and packed color+label, the projected
// guidance Dc (depth) and Sc (class probabilities, C per pixel).
//
//   label - hole pixels where the projected surface mass of the classes 1..C-1 (class 0 is
//           empty/unknown) is at least min_mass get the most probable of those classes and are
//           marked for filling; their confidence is that class's probability in Sc (0 at the
//           pixels not marked).
//   depth - marked pixels: where the total mass m = sum_c Sc >= confident_mass the expected
//           hit depth given a hit, (Dc - (1 - m) far) / m; elsewhere a multi-scale fill from known depths (the mean of
//           known pixels on a sparse 5x5 pattern at radius 2, 4, 8, 16: the first radius with
//           any); unmarked when neither gives a depth.
//   color - marked pixels: the same multi-scale fill from known pixels of the same label
//           (falling back to any label).

struct Params {
    width: u32,
    height: u32,
    channels: u32,
    offset: u32,        // pixel offset of this view inside the splat buffers
    far: f32,
    min_mass: f32,
    confident_mass: f32,
    depth_offset: f32,  // added to Dc-derived depths (rays enter surface voxels early)
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> splat_depth: array<f32>;
@group(0) @binding(2) var<storage, read> splat_attr: array<u32>;
@group(0) @binding(3) var<storage, read> dc: array<f32>;
@group(0) @binding(4) var<storage, read> sc: array<f32>;
@group(0) @binding(5) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(6) var<storage, read_write> out_attr: array<u32>;
@group(0) @binding(7) var<storage, read_write> mask: array<u32>;
@group(0) @binding(8) var<storage, read> in_depth: array<f32>;
@group(0) @binding(9) var<storage, read> in_attr: array<u32>;
@group(0) @binding(10) var<storage, read> in_mask: array<u32>;
@group(0) @binding(11) var<storage, read_write> confidence: array<f32>;

fn known(p: u32) -> bool {
    return splat_depth[params.offset + p] > 0.0;
}

@compute @workgroup_size(64)
fn label(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if (p >= params.width * params.height) {
        return;
    }
    let c = params.channels;
    out_depth[p] = splat_depth[params.offset + p];
    out_attr[p] = splat_attr[params.offset + p];
    mask[p] = 0u;
    confidence[p] = 0.0;
    if (known(p)) {
        return;
    }
    var mass = 0.0;
    var best = 0u;
    var best_p = -1.0;
    for (var k = 1u; k < c; k++) {
        let s = sc[p * c + k];
        mass += s;
        if (s > best_p) {
            best = k;
            best_p = s;
        }
    }
    if (mass >= params.min_mass && best > 0u) {
        mask[p] = 1u;
        out_attr[p] = best << 24u;
        confidence[p] = best_p;
    }
}

// Mean of known pixels around (x, y) on a 5x5 pattern of stride r/2, the first radius with any;
// `same` restricts to pixels of label `want`. Returns (sum, count) of the chosen radius.
fn gather_depth(x: i32, y: i32) -> vec2<f32> {
    for (var r = 2; r <= 16; r *= 2) {
        var sum = 0.0;
        var n = 0.0;
        let s = r / 2;
        for (var dy = -2; dy <= 2; dy++) {
            for (var dx = -2; dx <= 2; dx++) {
                let qx = x + dx * s;
                let qy = y + dy * s;
                if (qx >= 0 && qy >= 0 && qx < i32(params.width) && qy < i32(params.height)) {
                    let q = u32(qy) * params.width + u32(qx);
                    if (known(q)) {
                        sum += splat_depth[params.offset + q];
                        n += 1.0;
                    }
                }
            }
        }
        if (n > 0.0) {
            return vec2<f32>(sum, n);
        }
    }
    return vec2<f32>(0.0, 0.0);
}

@compute @workgroup_size(64)
fn depth(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if (p >= params.width * params.height || in_mask[p] == 0u) {
        return;
    }
    let c = params.channels;
    var mass = 0.0;
    for (var k = 0u; k < c; k++) {
        mass += sc[p * c + k];
    }
    if (mass >= params.confident_mass) {
        out_depth[p] = (dc[p] - (1.0 - mass) * params.far) / mass + params.depth_offset;
        return;
    }
    let g = gather_depth(i32(p % params.width), i32(p / params.width));
    if (g.y > 0.0) {
        out_depth[p] = g.x / g.y;
    } else {
        mask[p] = 0u;
    }
}

@compute @workgroup_size(64)
fn color(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if (p >= params.width * params.height || in_mask[p] == 0u) {
        return;
    }
    let want = in_attr[p] >> 24u;
    let x = i32(p % params.width);
    let y = i32(p / params.width);
    var found = false;
    var rgb = vec3<f32>(0.5);
    for (var pass_ = 0u; pass_ < 2u && !found; pass_++) {
        for (var r = 2; r <= 16 && !found; r *= 2) {
            var sum = vec3<f32>(0.0);
            var n = 0.0;
            let s = r / 2;
            for (var dy = -2; dy <= 2; dy++) {
                for (var dx = -2; dx <= 2; dx++) {
                    let qx = x + dx * s;
                    let qy = y + dy * s;
                    if (qx >= 0 && qy >= 0 && qx < i32(params.width) && qy < i32(params.height)) {
                        let q = u32(qy) * params.width + u32(qx);
                        let a = splat_attr[params.offset + q];
                        if (known(q) && (pass_ == 1u || (a >> 24u) == want)) {
                            sum += vec3<f32>(f32(a & 255u), f32((a >> 8u) & 255u), f32((a >> 16u) & 255u));
                            n += 1.0;
                        }
                    }
                }
            }
            if (n > 0.0) {
                rgb = sum / n / 255.0;
                found = true;
            }
        }
    }
    let q = vec3<u32>(round(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)) * 255.0));
    out_attr[p] = q.x | (q.y << 8u) | (q.z << 16u) | (want << 24u);
}
