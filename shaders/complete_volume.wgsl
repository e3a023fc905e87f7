// Non-learned volume completion from the partial cloud (host side: src/complete/stages.rs,
// float reference: src/complete/stages_cpu.rs).
// One invocation per grid column (x, z), walking y from the top down:
//   observed occupied voxel      -> V = occupied_v, logits one-hot of its label
//   observed free space (tsdf>0) -> V = free_v, logits one-hot of class 0 (empty)
//   unobserved (tsdf<0):
//     lowest layer (the floor)   -> occupied, floor
//     below an observed wall     -> occupied, wall (walls continue down behind furniture), once
//                                   the column has `wall_run` observed wall voxels above (one
//                                   stray voxel a segmentation net called wall must not drop a
//                                   wall to the floor: src/complete/stages.rs)
//     otherwise                  -> V = unknown_v, logits of class 0 (no surface evidence)
// With `relabel` set, an occupied voxel (observed or prior) whose `classes` entry is not 0 takes
// that class instead (the learned volume's labels on this grid: src/complete/fuse.rs).

struct Params {
    dims: vec3<u32>,
    channels: u32,
    occupied_v: f32,
    free_v: f32,
    unknown_v: f32,
    logit: f32,
    relabel: u32,
    wall_run: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> occupancy: array<f32>;
@group(0) @binding(2) var<storage, read> labels: array<f32>;
@group(0) @binding(3) var<storage, read> tsdf: array<f32>;
@group(0) @binding(4) var<storage, read_write> out_v: array<f32>;
@group(0) @binding(5) var<storage, read_write> out_s: array<f32>;
@group(0) @binding(6) var<storage, read> classes: array<u32>;

const FLOOR: u32 = 2u;
const WALL: u32 = 3u;

fn assign(v: u32, empty: f32, own: u32) {
    out_v[v] = empty;
    var label = own;
    if (params.relabel != 0u && empty < 0.5 && classes[v] != 0u) {
        label = classes[v];
    }
    for (var k = 0u; k < params.channels; k++) {
        out_s[v * params.channels + k] = select(0.0, params.logit, k == label);
    }
}

@compute @workgroup_size(64)
fn complete_columns(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let d = params.dims;
    if (col >= d.x * d.z) {
        return;
    }
    let x = col / d.z;
    let z = col % d.z;
    var walls = 0u;
    for (var yy = 0u; yy < d.y; yy++) {
        let y = d.y - 1u - yy;
        let v = (x * d.y + y) * d.z + z;
        if (occupancy[v] > 0.0) {
            let l = u32(labels[v]);
            assign(v, params.occupied_v, l);
            if (l == WALL) {
                walls += 1u;
            }
        } else if (tsdf[v] > 0.0) {
            assign(v, params.free_v, 0u);
        } else if (y == 0u) {
            assign(v, params.occupied_v, FLOOR);
        } else if (walls >= params.wall_run) {
            assign(v, params.occupied_v, WALL);
        } else {
            assign(v, params.unknown_v, 0u);
        }
    }
}

