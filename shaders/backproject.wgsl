// Back-projection: depth (+ color/label) image -> points at pixel centres, in row-major pixel
// order (host side and CPU reference: src/render/backproject.rs).
//
//   count_rows - per image row: pixels with a valid depth (finite, > 0) that the mask selects.
//   scan_rows  - one invocation: exclusive prefix sum over rows; counts[height] = total.
//   emit_rows  - per image row: write its points at the row's offset (deterministic order).

//#include pinhole

struct Params {
    cam: Pinhole,       // world_from_camera
    use_mask: u32,
    row0: u32,          // image row of the band's row 0 (cam.height = the band's rows)
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> attr: array<u32>;
@group(0) @binding(3) var<storage, read> mask: array<u32>;
@group(0) @binding(4) var<storage, read_write> counts: array<u32>;
@group(0) @binding(5) var<storage, read_write> out_points: array<vec4<u32>>;

fn selected(p: u32) -> bool {
    let d = depth[p];
    let finite = (bitcast<u32>(d) & 0x7f800000u) != 0x7f800000u;
    return finite && d > 0.0 && (params.use_mask == 0u || mask[p] != 0u);
}

@compute @workgroup_size(64)
fn count_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    if (j >= params.cam.height) {
        return;
    }
    var n = 0u;
    for (var i = 0u; i < params.cam.width; i++) {
        if (selected(j * params.cam.width + i)) {
            n++;
        }
    }
    counts[j] = n;
}

@compute @workgroup_size(1)
fn scan_rows() {
    var total = 0u;
    for (var j = 0u; j < params.cam.height; j++) {
        let n = counts[j];
        counts[j] = total;
        total += n;
    }
    counts[params.cam.height] = total;
}

@compute @workgroup_size(64)
fn emit_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    if (j >= params.cam.height) {
        return;
    }
    var o = counts[j];
    for (var i = 0u; i < params.cam.width; i++) {
        let p = j * params.cam.width + i;
        if (selected(p)) {
            let z = depth[p];
            let x = ((f32(i) + 0.5 - params.cam.cx) * z) / params.cam.fx;
            let y = ((f32(j + params.row0) + 0.5 - params.cam.cy) * z) / params.cam.fy;
            let c = vec3<f32>(x, y, z);
            let w = vec3<f32>(
                dot(params.cam.m0.xyz, c) + params.cam.m0.w,
                dot(params.cam.m1.xyz, c) + params.cam.m1.w,
                dot(params.cam.m2.xyz, c) + params.cam.m2.w,
            );
            out_points[o] = vec4<u32>(bitcast<vec3<u32>>(w), attr[p]);
            o++;
        }
    }
}
