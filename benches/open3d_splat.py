"""The splat batch against Open3D's CPU point projection: the same cloud into the same cameras,
timed in one process, so the ratio is from one run.

    cssc demo -o demo_out                       # writes demo_out/input.ply (the input, back-projected)
    python benches/open3d_splat.py demo_out/input.ply [--repeats 5]

Needs the `cssc` Python package (python/) and open3d (`pip install open3d-cpu`).

The batch is the shape of `cssc bench`'s splat rows and benches/splat.rs: 20 views of 224x224
on a ring around the cloud's centre plus one 640x480 view. Open3D:
`t.geometry.PointCloud.project_to_rgbd_image` per camera (z-buffered, one pixel per point, on
the CPU with all cores). cssc: `cssc.splat` into the same cameras with one pixel per point
(`point_size=1`, Open3D's footprint) and with the default density-adaptive footprint. Both copy
depth and color into numpy. The covered pixels of the two one-pixel splats are compared, so
both did the same work.
"""

import argparse
import time

import numpy as np
import open3d as o3d

import cssc


def batch_cameras(center):
    cams = []
    for k in range(20):
        a = 2 * np.pi * k / 20
        eye = [center[0] + 2.5 * np.sin(a), 1.6, center[2] + 2.5 * np.cos(a)]
        cams.append(cssc.Camera.look_at(eye, list(center), 224, 224, 180.0))
    cams.append(cssc.Camera.look_at([center[0], 1.6, center[2] + 2.5], list(center), 640, 480, 525.0))
    return cams


def open3d_splat(pcd, cams):
    out = []
    for c in cams:
        k = o3d.core.Tensor(
            [[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]], o3d.core.Dtype.Float64
        )
        ext = o3d.core.Tensor(np.linalg.inv(c.world_from_camera.astype(np.float64)))
        rgbd = pcd.project_to_rgbd_image(c.width, c.height, k, ext, 1000.0, 6.0)
        out.append((np.asarray(rgbd.depth), np.asarray(rgbd.color)))
    return out


def cssc_splat(cloud, cams, point_size):
    """Depth maps per camera: the ring in one call (one size per call), the 640x480 in another."""
    ring = cssc.splat(cloud, cams[:20], point_size=point_size)
    big = cssc.splat(cloud, cams[20:], point_size=point_size)
    return list(ring["depth"]) + list(big["depth"])


def median_s(f, repeats):
    t = []
    for _ in range(repeats):
        s = time.perf_counter()
        r = f()
        t.append(time.perf_counter() - s)
    return sorted(t)[len(t) // 2], r


def main():
    p = argparse.ArgumentParser()
    p.add_argument("points")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    cloud = cssc.Cloud.from_ply(a.points)
    pts = cloud.points.astype(np.float32)
    pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))
    pcd.point.colors = o3d.core.Tensor(cloud.colors.astype(np.float32) / 255.0)
    cams = batch_cameras(pts.mean(axis=0).astype(np.float64))

    open3d_splat(pcd, cams)  # warm-up
    cssc_splat(cloud, cams, 1)
    cssc_splat(cloud, cams, None)
    t_o3d, o3d_maps = median_s(lambda: open3d_splat(pcd, cams), a.repeats)
    t_p1, p1 = median_s(lambda: cssc_splat(cloud, cams, 1), a.repeats)
    t_ad, _ = median_s(lambda: cssc_splat(cloud, cams, None), a.repeats)

    # Same work: the share of pixels each one-pixel splat covers (Open3D rounds u, v to the
    # nearest pixel where SPEC.md floors them, so the covered pixels themselves differ).
    ours = np.mean([float((m > 0).mean()) for m in p1])
    theirs = np.mean([float((d > 0).mean()) for d, _ in o3d_maps])
    print(f"{len(cloud)} points, {len(cams)} cameras (20 x 224x224 + 640x480), Open3D "
          f"{o3d.__version__} on the CPU, cssc on its default adapter")
    print(f"pixels covered with one pixel per point: cssc {ours:.4f}, Open3D {theirs:.4f}")
    print(f"Open3D project_to_rgbd_image: {1e3 * t_o3d:.1f} ms")
    print(f"cssc.splat point_size=1:       {1e3 * t_p1:.1f} ms  ({t_o3d / t_p1:.2f}x Open3D)")
    print(f"cssc.splat adaptive:           {1e3 * t_ad:.1f} ms  ({t_o3d / t_ad:.2f}x Open3D)")


if __name__ == "__main__":
    main()
