// A pinhole camera as the kernels see it (host side: camera::GpuPinhole): the rows of a 3x4
// pose (world_from_camera or camera_from_world, as the kernel's binding says) and the
// intrinsics. Included by kernel families with `//#include pinhole`.

struct Pinhole {
    m0: vec4<f32>,
    m1: vec4<f32>,
    m2: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    _p0: u32,
    _p1: u32,
}

// The pose applied to a point.
fn pinhole_apply(c: Pinhole, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(c.m0.xyz, p) + c.m0.w, dot(c.m1.xyz, p) + c.m1.w, dot(c.m2.xyz, p) + c.m2.w);
}

// The pose's rotation applied to a direction.
fn pinhole_rotate(c: Pinhole, d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(c.m0.xyz, d), dot(c.m1.xyz, d), dot(c.m2.xyz, d));
}

// Pixel coordinates (u, v) of a camera-frame point with z > 0.
fn pinhole_project(c: Pinhole, p: vec3<f32>) -> vec2<f32> {
    return vec2<f32>((c.fx * p.x) / p.z + c.cx, (c.fy * p.y) / p.z + c.cy);
}

// Camera-frame direction (z = 1) through the centre of pixel (i, j).
fn pinhole_pixel_dir(c: Pinhole, i: u32, j: u32) -> vec3<f32> {
    return vec3<f32>((f32(i) + 0.5 - c.cx) / c.fx, (f32(j) + 0.5 - c.cy) / c.fy, 1.0);
}
