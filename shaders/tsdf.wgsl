// SSCNet's flipped-TSDF input encoding (host side and CPU reference: src/volume/tsdf.rs).
//
//   mark_surface - per depth pixel: back-project its centre, mark the voxel it falls in.
//   edt_x/y/z    - separable squared distance to the nearest marked voxel within +-margin
//                  voxels per axis (together: the exact Euclidean minimum over SSCNet's cube
//                  search window), 2*margin+1 taps per voxel and pass.
//   encode       - per voxel centre: depth test against the input (sign + in observed free
//                  space, - behind the surface), v = sign * min(1, dist / margin) where the
//                  surface is within 2*margin along the ray, else sign; out of view or behind
//                  the camera 1, missing depth -1; then sign(v) * max(0.001, 1 - |v|).

//#include pinhole

struct Params {
    origin: vec3<f32>,
    voxel: f32,
    dims: vec3<u32>,
    margin: u32,
    to_world: Pinhole,  // world_from_camera
    to_camera: Pinhole, // camera_from_world (same intrinsics)
    axis: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read_write> surface: array<u32>;
@group(0) @binding(3) var<storage, read> src: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;
@group(0) @binding(5) var<storage, read> surface_in: array<u32>;

const FAR_D2: f32 = 1.0e9;

fn voxel_count() -> u32 {
    return params.dims.x * params.dims.y * params.dims.z;
}

fn flat(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

@compute @workgroup_size(64)
fn mark_surface(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = flat(gid);
    if (p >= params.to_world.width * params.to_world.height) {
        return;
    }
    let z = depth[p];
    if (!(z > 0.0) || z > 1.0e6) {
        return;
    }
    let i = f32(p % params.to_world.width) + 0.5;
    let j = f32(p / params.to_world.width) + 0.5;
    let k = params.to_world;
    let c = vec3<f32>((i - k.cx) * z / k.fx, (j - k.cy) * z / k.fy, z);
    let w = pinhole_apply(k, c);
    let g = floor((w - params.origin) / params.voxel);
    if (all(g >= vec3<f32>(0.0)) && all(g < vec3<f32>(params.dims))) {
        let v = (u32(g.x) * params.dims.y + u32(g.y)) * params.dims.z + u32(g.z);
        surface[v] = 1u;
    }
}

fn coords(v: u32) -> vec3<i32> {
    return vec3<i32>(i32(v / (params.dims.y * params.dims.z)), i32((v / params.dims.z) % params.dims.y), i32(v % params.dims.z));
}

fn lin(c: vec3<i32>) -> u32 {
    return (u32(c.x) * params.dims.y + u32(c.y)) * params.dims.z + u32(c.z);
}

// One separable pass along `params.axis`; the x pass reads the surface marks.
@compute @workgroup_size(64)
fn edt(@builtin(global_invocation_id) gid: vec3<u32>) {
    let v = flat(gid);
    if (v >= voxel_count()) {
        return;
    }
    let a = params.axis;
    let c = coords(v);
    let m = i32(params.margin);
    let n = i32(params.dims[a]);
    var best = FAR_D2;
    for (var d = -m; d <= m; d++) {
        var q = c;
        q[a] += d;
        if (q[a] < 0 || q[a] >= n) {
            continue;
        }
        var g = FAR_D2;
        if (a == 0u) {
            if (surface_in[lin(q)] != 0u) {
                g = 0.0;
            }
        } else {
            g = src[lin(q)];
        }
        best = min(best, g + f32(d * d));
    }
    dst[v] = best;
}

@compute @workgroup_size(64)
fn encode(@builtin(global_invocation_id) gid: vec3<u32>) {
    let v = flat(gid);
    if (v >= voxel_count()) {
        return;
    }
    let g = coords(v);
    let w = params.origin + (vec3<f32>(g) + vec3<f32>(0.5)) * params.voxel;
    let c = pinhole_apply(params.to_camera, w);
    var t = 1.0;
    if (c.z > 0.0) {
        let uv = pinhole_project(params.to_camera, c);
        let u = uv.x;
        let vv = uv.y;
        if (u >= 0.0 && vv >= 0.0 && u < f32(params.to_world.width) && vv < f32(params.to_world.height)) {
            let d = depth[u32(floor(vv)) * params.to_world.width + u32(floor(u))];
            if (d == 0.0) {
                t = -1.0;
            } else if (d > 0.0 && d <= 10.0) {
                let ray = sqrt(1.0 + (c.x / c.z) * (c.x / c.z) + (c.y / c.z) * (c.y / c.z));
                let dist = (d - c.z) * ray;
                let sign = select(-1.0, 1.0, dist >= 0.0);
                t = sign;
                if (abs(dist) < 2.0 * f32(params.margin) * params.voxel) {
                    t = sign * min(1.0, sqrt(src[v]) / f32(params.margin));
                }
            }
        }
    }
    let s = select(-1.0, 1.0, t >= 0.0);
    dst[v] = s * max(0.001, 1.0 - abs(t));
}
