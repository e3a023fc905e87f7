"""cssc in Python: point cloud scene completion from one RGB-D image, in-process.

Arrays are numpy. Images are (H, W, 3) uint8 sRGB, (H, W) depth in depth units (``depth_scale``
per meter, 1000 = millimeters, 0 = missing) and (H, W) uint8 class ids 0..11; clouds hold
(N, 3) float32 points in meters, (N, 3) uint8 colors and (N,) uint8 labels. Conventions,
metrics and report fields are those of the ``cssc`` command line (SPEC.md); the same inputs
and options give the same results. Errors of the engine raise :class:`Error` with the command
line's one-line message; wrong shapes or dtypes raise ``ValueError`` naming the argument.
The GPU work runs with the GIL released.

    import cssc
    cam = cssc.Camera.from_json("camera.json")
    rgb, depth = cssc.read_rgb("rgb.png"), cssc.read_depth("depth.png")
    cloud, report = cssc.complete(rgb, depth, cam)
    print(cssc.evaluate(cloud, cssc.Cloud.from_ply("gt.ply"))["cd_l1"])
"""

import json as _json

import numpy as _np

from . import _cssc
from ._cssc import Camera, Cloud, Error

__all__ = [
    "Camera",
    "Cloud",
    "Device",
    "Error",
    "backproject",
    "complete",
    "evaluate",
    "project",
    "project_backward",
    "read_depth",
    "read_label",
    "read_rgb",
    "splat",
]


def _array(x, name, dtype, shape, kinds=None):
    """`x` as a C-contiguous array of `dtype` whose shape matches `shape` (None = any size).

    Values of another dtype are accepted only when their kind is in `kinds` (and converted)."""
    a = _np.asarray(x)
    if a.dtype != dtype:
        if kinds is None or a.dtype.kind not in kinds:
            raise ValueError(f"{name} must be {_np.dtype(dtype).name}, got {a.dtype.name}")
        a = a.astype(dtype)
    if a.ndim != len(shape) or any(w is not None and w != s for w, s in zip(shape, a.shape)):
        want = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return _np.ascontiguousarray(a)


def _camera(camera, name="camera"):
    if not isinstance(camera, Camera):
        raise ValueError(f"{name} must be a cssc.Camera, got {type(camera).__name__}")
    return camera


def _cloud(cloud, name):
    if not isinstance(cloud, Cloud):
        raise ValueError(f"{name} must be a cssc.Cloud, got {type(cloud).__name__}")
    return cloud


def _frame(rgb, depth, camera, label, depth_scale):
    camera = _camera(camera)
    h, w = camera.height, camera.width
    rgb = _array(rgb, "rgb", _np.uint8, (h, w, 3))
    if not (_np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale must be positive, got {depth_scale}")
    d = _np.asarray(depth)
    if d.dtype.kind not in "uif":
        raise ValueError(f"depth must be an integer or float array, got {d.dtype.name}")
    d = _array(d, "depth", _np.float32, (h, w), kinds="uif")
    # the command line's rule for a depth PNG: units as float32 over float32 units per meter
    d = _np.ascontiguousarray(d / _np.float32(depth_scale), dtype=_np.float32)
    if label is not None:
        label = _array(label, "label", _np.uint8, (h, w))
        if label.size and label.max() > 11:
            raise ValueError(f"label holds class id {int(label.max())}; ids are 0..11")
    return rgb, d, label


class Device:
    """The GPU cssc runs on: the adapter the command line would choose (``WGPU_BACKEND``,
    ``WGPU_ADAPTER_NAME``, ``CUDA_VISIBLE_DEVICES``), shared by every call of the process."""

    def __init__(self):
        self._info = _json.loads(_cssc.device_info())

    def info(self):
        """Adapter name, type, backend, driver, features and limits (``cssc info --json``)."""
        return dict(self._info)

    def __repr__(self):
        return f"Device({self._info['name']!r}, {self._info['backend']})"


def read_rgb(path):
    """An 8-bit RGB PNG as (H, W, 3) uint8."""
    return _cssc.read_rgb(str(path))


def read_depth(path):
    """A 16-bit depth PNG as (H, W) uint16 depth units (0 = missing)."""
    return _cssc.read_depth_units(str(path))


def read_label(path):
    """An 8-bit label PNG as (H, W) uint8 class ids."""
    return _cssc.read_label(str(path))


def backproject(rgb, depth, camera, label=None, depth_scale=1000.0):
    """Every pixel with a depth becomes a point at its pixel centre: a :class:`Cloud`."""
    rgb, depth, label = _frame(rgb, depth, camera, label, depth_scale)
    return _cssc.backproject(rgb, depth, camera, label)


def splat(cloud, cameras, point_size=None, cell=0.05):
    """Splat `cloud` into one camera or a list of cameras of one size.

    Returns a dict of arrays stacked over the cameras: ``rgb`` (B, H, W, 3) uint8, ``depth``
    (B, H, W) float32 meters (0 where no point landed), ``label`` (B, H, W) uint8 and ``hole``
    (B, H, W) uint8 (255 where no point landed). ``point_size=N``: N x N pixel squares (1 = the
    exact pixel); else the density-adaptive footprint with density cell `cell` meters."""
    _cloud(cloud, "cloud")
    if isinstance(cameras, Camera):
        cameras = [cameras]
    cameras = [_camera(c, f"cameras[{k}]") for k, c in enumerate(cameras)]
    if not cameras:
        raise ValueError("cameras must hold at least one camera")
    size = (cameras[0].width, cameras[0].height)
    for k, c in enumerate(cameras):
        if (c.width, c.height) != size:
            raise ValueError(
                f"cameras[{k}] is {c.width}x{c.height} but cameras[0] is {size[0]}x{size[1]}"
            )
    if point_size is not None and not (1 <= int(point_size) <= 64):
        raise ValueError(f"point_size must be 1..64, got {point_size}")
    if not (_np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive length, got {cell}")
    rgb, depth, label, hole = _cssc.splat(
        cloud, cameras, None if point_size is None else int(point_size), float(cell)
    )
    return {"rgb": rgb, "depth": depth, "label": label, "hole": hole}


def complete(
    rgb,
    depth,
    camera,
    label=None,
    config="tiny",
    planner=None,
    max_views=None,
    depth_scale=1000.0,
    seed=0,
    stages=None,
    weights=None,
    progress=None,
    keep_flying_pixels=False,
):
    """The method on one frame, the same run as ``cssc complete``: ``(cloud, report)``.

    `config` is ``"tiny"`` or ``"paper"`` (None: tiny on a CPU adapter, else paper), `planner`
    one of a3c, a3c-no-hole, a3c-no-3d, dqn, u5, u10, u20, greedy or random (None: a3c where its
    weights are in the weights folder, else greedy, as ``cssc complete``), `stages` ``"learned"`` or ``"classical"``
    (None: learned where the weights are present), `weights` a weights folder. Without `label`
    the segmentation net labels the input. A `camera` without a pose (``Camera(w, h, fx, fy,
    cx, cy)``, ``Camera.from_open3d(intrinsic)``) gets one from the depth: the floor and the
    walls (``report["input"]`` says which, and the pose used). `progress(step)` is called after
    every step with the step's record (a dict, as in ``report["steps"]``). The report is
    ``report.json``'s content; the cloud's ``source`` and ``confidence`` say which points were
    observed and which filled (and at which step). The depth's missing values (0, NaN, inf) and
    flying pixels are dropped as ``cssc complete`` drops them (``keep_flying_pixels`` keeps the
    latter)."""
    rgb, depth, label = _frame(rgb, depth, camera, label, depth_scale)
    if max_views is not None and int(max_views) < 1:
        raise ValueError(f"max_views must be at least 1, got {max_views}")
    cb = None
    if progress is not None:
        if not callable(progress):
            raise ValueError("progress must be callable")

        def cb(step_json):
            progress(_json.loads(step_json))

    cloud, report = _cssc.complete(
        rgb,
        depth,
        camera,
        label,
        config,
        planner,
        None if max_views is None else int(max_views),
        int(seed),
        stages,
        None if weights is None else str(weights),
        cb,
        bool(keep_flying_pixels),
    )
    return cloud, _json.loads(report)


def evaluate(pred, gt, region=None):
    """Chamfer distance, completeness / accuracy and voxel IoU of `pred` against `gt`: the dict
    ``cssc eval --json`` prints. `region`: (x0, y0, z0, x1, y1, z1) meters."""
    _cloud(pred, "pred")
    _cloud(gt, "gt")
    if region is not None:
        region = [float(x) for x in region]
        if len(region) != 6:
            raise ValueError(f"region must hold 6 numbers, got {len(region)}")
    return _json.loads(_cssc.evaluate(pred, gt, region))


def _grid(grid):
    try:
        origin = [float(x) for x in grid["origin"]]
        voxel = float(grid["voxel_size"])
        dims = [int(x) for x in grid["dims"]]
    except (KeyError, TypeError) as e:
        raise ValueError(f"grid must be a dict with origin, voxel_size and dims ({e})") from None
    if len(origin) != 3 or len(dims) != 3:
        raise ValueError("grid origin and dims must hold 3 numbers each")
    return origin, voxel, dims


def _volume(V, S, grid):
    origin, voxel, dims = _grid(grid)
    V = _array(V, "V", _np.float32, tuple(dims), kinds="f")
    S = _array(S, "S", _np.float32, tuple(dims) + (None,), kinds="f")
    return V, S, origin, voxel, dims


def project(V, S, grid, camera, far=6.0):
    """The projection layer: ``(depth (H, W), seg (H, W, C))`` of the volume of empty
    probabilities `V` (X, Y, Z) and class logits `S` (X, Y, Z, C) on `grid` (a dict with
    ``origin``, ``voxel_size``, ``dims``, as the grid JSON) seen by `camera`; rays that leave the
    volume end at `far`."""
    V, S, origin, voxel, dims = _volume(V, S, grid)
    return _cssc.project(V, S, origin, voxel, dims, _camera(camera), float(far))


def project_backward(V, S, grid, camera, grad_depth, grad_seg=None, far=6.0):
    """Gradients ``(dL/dV, dL/dS)`` of ``L = sum(grad_depth * depth) + sum(grad_seg * seg)``."""
    V, S, origin, voxel, dims = _volume(V, S, grid)
    camera = _camera(camera)
    h, w = camera.height, camera.width
    gd = _array(grad_depth, "grad_depth", _np.float32, (h, w), kinds="f")
    gs = None
    if grad_seg is not None:
        gs = _array(grad_seg, "grad_seg", _np.float32, (h, w, S.shape[3]), kinds="f")
    return _cssc.project_backward(V, S, origin, voxel, dims, camera, gd, gs, float(far))
