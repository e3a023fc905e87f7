"""The cost of calling cssc from Python: `cssc.splat` of a 300k-point cloud into 20 views of
224x224 (argument checks, the call, maps copied into numpy) against the same splat timed inside
Rust in the same process (`_cssc.time_splat_in_rust`, maps read back to Rust vectors).

    python splat_overhead.py POINTS.ply [--repeats 10]
"""

import argparse
import time

import numpy as np

import cssc
from cssc import _cssc


def ring_cameras(center, n=20, radius=2.5, height=1.6, size=224, f=180.0):
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = [center[0] + radius * np.sin(a), height, center[2] + radius * np.cos(a)]
        cams.append(cssc.Camera.look_at(eye, list(center), size, size, f))
    return cams


def main():
    p = argparse.ArgumentParser()
    p.add_argument("points")
    p.add_argument("--repeats", type=int, default=10)
    a = p.parse_args()
    cloud = cssc.Cloud.from_ply(a.points)
    center = cloud.points.mean(axis=0).astype(np.float64)
    cams = ring_cameras(center)
    cssc.splat(cloud, cams)  # warm-up: kernels built, buffers pooled
    _cssc.time_splat_in_rust(cloud, cams, 1)
    rust = _cssc.time_splat_in_rust(cloud, cams, a.repeats)
    t = time.perf_counter()
    for _ in range(a.repeats):
        maps = cssc.splat(cloud, cams)
    py = (time.perf_counter() - t) / a.repeats
    covered = float((maps["hole"] == 0).mean())
    print(f"{len(cloud)} points x {len(cams)} views of 224x224 ({100 * covered:.0f}% covered): "
          f"Python {1e3 * py:.1f} ms, Rust {1e3 * rust:.1f} ms, ratio {py / rust:.3f}")


if __name__ == "__main__":
    main()
