// Voxelization of a labeled cloud (host side and CPU reference: src/volume/voxelize.rs).
//
//   histogram  - per point: count its label in its voxel, for the voxels of one slab of x
//                (a slab's histogram fits one storage binding).
//   resolve    - per voxel of the slab: occupancy (any point) and majority label: the most
//                frequent non-zero label, ties to the lower id; 0 when only label-0 points.
//   downsample - per coarse block of f^3 voxels (SSCNet's ground-truth rule): empty when more
//                than 95% of its voxels are empty, else the most frequent non-empty label.

const L: u32 = 12u;
const PPI: u32 = 8u;

struct Params {
    origin: vec3<f32>,
    inv_voxel: f32,
    dims: vec3<u32>,
    num_points: u32,
    slab_x0: u32,
    slab_nx: u32,
    factor: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> points: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> hist: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> occupancy: array<f32>;
@group(0) @binding(4) var<storage, read_write> labels: array<f32>;
@group(0) @binding(5) var<storage, read> fine: array<f32>;
@group(0) @binding(6) var<storage, read_write> coarse: array<f32>;

@compute @workgroup_size(64)
fn histogram(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var r = 0u; r < PPI; r++) {
        let i = wid.x * 64u * PPI + r * 64u + lid;
        if (i >= params.num_points) {
            return;
        }
        let q = points[i];
        let p = bitcast<vec3<f32>>(q.xyz);
        let c = floor((p - params.origin) * params.inv_voxel);
        let d = vec3<f32>(params.dims);
        if (all(c >= vec3<f32>(0.0)) && all(c < d)) {
            let x = u32(c.x);
            if (x >= params.slab_x0 && x < params.slab_x0 + params.slab_nx) {
                let v = ((x - params.slab_x0) * params.dims.y + u32(c.y)) * params.dims.z + u32(c.z);
                atomicAdd(&hist[v * L + min(q.w >> 24u, L - 1u)], 1u);
            }
        }
    }
}

@compute @workgroup_size(64)
fn resolve(@builtin(global_invocation_id) gid: vec3<u32>) {
    let v = gid.x + gid.y * 65535u * 64u;
    if (v >= params.slab_nx * params.dims.y * params.dims.z) {
        return;
    }
    var total = 0u;
    var best = 0u;
    var best_n = 0u;
    for (var l = 0u; l < L; l++) {
        let n = atomicLoad(&hist[v * L + l]);
        total += n;
        if (l > 0u && n > best_n) {
            best = l;
            best_n = n;
        }
    }
    occupancy[v] = select(0.0, 1.0, total > 0u);
    labels[v] = f32(best);
}

@compute @workgroup_size(64)
fn downsample(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = params.factor;
    let cd = params.dims / f;
    let b = gid.x + gid.y * 65535u * 64u;
    if (b >= cd.x * cd.y * cd.z) {
        return;
    }
    let bx = b / (cd.y * cd.z);
    let by = (b / cd.z) % cd.y;
    let bz = b % cd.z;
    var counts: array<u32, L>;
    for (var dx = 0u; dx < f; dx++) {
        for (var dy = 0u; dy < f; dy++) {
            for (var dz = 0u; dz < f; dz++) {
                let x = bx * f + dx;
                let y = by * f + dy;
                let z = bz * f + dz;
                let l = min(u32(fine[(x * params.dims.y + y) * params.dims.z + z]), L - 1u);
                counts[l]++;
            }
        }
    }
    var best = 0u;
    var best_n = 0u;
    for (var l = 1u; l < L; l++) {
        if (counts[l] > best_n) {
            best = l;
            best_n = counts[l];
        }
    }
    // Empty when more than 95% of the block is empty.
    let empty = f32(counts[0]) > 0.95 * f32(f * f * f);
    coarse[b] = select(f32(best), 0.0, empty);
}
