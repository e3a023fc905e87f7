// Triangle-mesh rendering of ground-truth RGB, depth and labels (host side and CPU reference:
// src/render/raster.rs). No back-face culling (rooms are seen from inside).
//
//   raster  - per triangle and band of 16 rows: its screen bounding box (the near-clipped polygon's), and for every
//             pixel centre in it an exact ray-triangle intersection (Moller-Trumbore, t = camera
//             z); the nearest hit wins through a 64-bit atomic max of ~(depth bits << 32 | tri).
//   resolve - per pixel: the winning triangle's barycentrics again, then the material's texture
//             (nearest texel, repeat) or the interpolated vertex colors, the triangle's label.
// Meshes larger than one binding come in chunks of triangles (each with its own vertices): all
// chunks raster into one z-buffer, then each chunk shades the pixels its triangles won.

const TPI: u32 = 4u;
// Rows of the image per band: each invocation covers one triangle's box within one band, so
// no invocation walks a whole screen-sized triangle alone.
const BAND: u32 = 16u;
const NEAR: f32 = 0.01;

//#include pinhole

struct Params {
    cam: Pinhole,      // camera_from_world
    num_tris: u32,     // triangles in this chunk
    far: f32,
    base: u32,         // global index of the chunk's first triangle
    first_chunk: u32,  // resolve: 1 = also write depth and clear holes
}

struct Material {
    color: u32,        // packed rgb
    tex_offset: u32,
    tex_width: u32,    // 0 = no texture
    tex_height: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> tris: array<vec4<u32>>;      // i0, i1, i2, material | label << 24
@group(0) @binding(3) var<storage, read_write> zbuf: array<atomic<u64>>;
@group(0) @binding(4) var<storage, read> zread: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read> colors: array<u32>;           // per vertex, packed rgb
@group(0) @binding(6) var<storage, read> uvs: array<vec2<f32>>;        // per vertex
@group(0) @binding(7) var<storage, read> materials: array<Material>;
@group(0) @binding(8) var<storage, read> texels: array<u32>;
@group(0) @binding(9) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(10) var<storage, read_write> out_attr: array<u32>;


// Moller-Trumbore from the camera centre: (t, b1, b2), t < 0 when missed.
fn intersect(d: vec3<f32>, a: vec3<f32>, b: vec3<f32>, c: vec3<f32>) -> vec3<f32> {
    let e1 = b - a;
    let e2 = c - a;
    let p = cross(d, e2);
    let det = dot(e1, p);
    if (abs(det) < 1e-12) {
        return vec3<f32>(-1.0, 0.0, 0.0);
    }
    let inv = 1.0 / det;
    let s = -a;
    let u = dot(s, p) * inv;
    if (u < 0.0 || u > 1.0) {
        return vec3<f32>(-1.0, 0.0, 0.0);
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if (v < 0.0 || u + v > 1.0) {
        return vec3<f32>(-1.0, 0.0, 0.0);
    }
    return vec3<f32>(dot(e2, q) * inv, u, v);
}


struct Box2 {
    lo: vec2<f32>,
    hi: vec2<f32>,
}

fn grow(b: Box2, p: vec2<f32>) -> Box2 {
    return Box2(min(b.lo, p), max(b.hi, p));
}

fn raster_tri(t: u32, band: u32) {
    let tri = tris[t];
    let a = pinhole_apply(params.cam, positions[tri.x].xyz);
    let b = pinhole_apply(params.cam, positions[tri.y].xyz);
    let c = pinhole_apply(params.cam, positions[tri.z].xyz);
    // Screen box of the triangle clipped at z = NEAR: kept vertices and edge crossings.
    var bx = Box2(vec2<f32>(3.4e38), vec2<f32>(-3.4e38));
    var visible = false;
    let v = array<vec3<f32>, 3>(a, b, c);
    for (var k = 0u; k < 3u; k++) {
        let p = v[k];
        let q = v[(k + 1u) % 3u];
        if (p.z >= NEAR) {
            bx = grow(bx, pinhole_project(params.cam, p));
            visible = true;
        }
        if ((p.z < NEAR) != (q.z < NEAR)) {
            let s = (NEAR - p.z) / (q.z - p.z);
            bx = grow(bx, pinhole_project(params.cam, mix(p, q, s)));
            visible = true;
        }
    }
    if (!visible) {
        return;
    }
    let w = f32(params.cam.width);
    let h = f32(params.cam.height);
    if (bx.hi.x < 0.0 || bx.hi.y < 0.0 || bx.lo.x > w || bx.lo.y > h) {
        return;
    }
    let i0 = u32(max(floor(bx.lo.x - 0.5), 0.0));
    let j0 = max(u32(max(floor(bx.lo.y - 0.5), 0.0)), band * BAND);
    let i1 = u32(min(ceil(bx.hi.x + 0.5), w - 1.0));
    let j1 = min(u32(min(ceil(bx.hi.y + 0.5), h - 1.0)), band * BAND + BAND - 1u);
    for (var j = j0; j <= j1; j++) {
        for (var i = i0; i <= i1; i++) {
            let hit = intersect(pinhole_pixel_dir(params.cam, i, j), a, b, c);
            if (hit.x >= NEAR && hit.x <= params.far) {
                let key = ~((u64(bitcast<u32>(hit.x)) << 32u) | u64(params.base + t));
                atomicMax(&zbuf[j * params.cam.width + i], key);
            }
        }
    }
}

@compute @workgroup_size(64)
fn raster(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < TPI; r++) {
        let t = wid.x * 64u * TPI + r * 64u + lid;
        if (t >= params.num_tris) {
            return;
        }
        raster_tri(t, wid.y);
    }
}

fn unpack(c: u32) -> vec3<f32> {
    return vec3<f32>(f32(c & 255u), f32((c >> 8u) & 255u), f32((c >> 16u) & 255u));
}

@compute @workgroup_size(64)
fn resolve(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x + gid.y * 65535u * 64u;
    if (p >= params.cam.width * params.cam.height) {
        return;
    }
    let k = zread[p];
    if (k.x == 0u && k.y == 0u) {
        if (params.first_chunk == 1u) {
            out_depth[p] = 0.0;
            out_attr[p] = 0u;
        }
        return;
    }
    if (params.first_chunk == 1u) {
        out_depth[p] = bitcast<f32>(~k.y);
    }
    // Only the chunk holding the winner shades it.
    if (~k.x < params.base || ~k.x - params.base >= params.num_tris) {
        return;
    }
    let t = ~k.x - params.base;
    let tri = tris[t];
    let a = pinhole_apply(params.cam, positions[tri.x].xyz);
    let b = pinhole_apply(params.cam, positions[tri.y].xyz);
    let c = pinhole_apply(params.cam, positions[tri.z].xyz);
    let hit = intersect(pinhole_pixel_dir(params.cam, p % params.cam.width, p / params.cam.width), a, b, c);
    let w = vec3<f32>(1.0 - hit.y - hit.z, hit.y, hit.z);
    let m = materials[tri.w & 0xffffffu];
    var rgb = vec3<f32>(0.0);
    if (m.tex_width > 0u) {
        let uv = uvs[tri.x] * w.x + uvs[tri.y] * w.y + uvs[tri.z] * w.z;
        let fu = fract(uv.x);
        let fv = 1.0 - fract(uv.y);  // OBJ texture v runs upwards in the image
        let x = min(u32(fu * f32(m.tex_width)), m.tex_width - 1u);
        let y = min(u32(fv * f32(m.tex_height)), m.tex_height - 1u);
        rgb = unpack(texels[m.tex_offset + y * m.tex_width + x]);
    } else {
        rgb = unpack(colors[tri.x]) * w.x + unpack(colors[tri.y]) * w.y + unpack(colors[tri.z]) * w.z;
    }
    let q = vec3<u32>(clamp(round(rgb), vec3<f32>(0.0), vec3<f32>(255.0)));
    out_attr[p] = q.x | (q.y << 8u) | (q.z << 16u) | ((tri.w >> 24u) << 24u);
}
