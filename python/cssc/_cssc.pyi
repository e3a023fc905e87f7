"""Type stubs of the compiled module (the package `cssc` re-exports and wraps it)."""

from typing import Callable, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt

class Error(RuntimeError): ...

class Camera:
    def __init__(
        self,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        world_from_camera: Optional[npt.NDArray[np.float32]] = None,
    ) -> None: ...
    @staticmethod
    def from_json(path: str, size: Optional[Tuple[int, int]] = None) -> "Camera": ...
    @staticmethod
    def from_open3d(intrinsic: object, extrinsic: Optional[npt.NDArray[np.float64]] = None) -> "Camera": ...
    @property
    def has_pose(self) -> bool: ...
    @staticmethod
    def look_at(
        eye: Sequence[float],
        target: Sequence[float],
        width: int = 640,
        height: int = 480,
        f: Optional[float] = None,
    ) -> "Camera": ...
    def to_json(self, path: str) -> None: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def world_from_camera(self) -> npt.NDArray[np.float32]: ...

class Cloud:
    def __init__(
        self,
        points: npt.ArrayLike,
        colors: Optional[npt.ArrayLike] = None,
        labels: Optional[npt.ArrayLike] = None,
    ) -> None: ...
    @staticmethod
    def from_ply(path: str) -> "Cloud": ...
    def to_ply(self, path: str) -> None: ...
    @property
    def points(self) -> npt.NDArray[np.float32]: ...
    @property
    def colors(self) -> npt.NDArray[np.uint8]: ...
    @property
    def labels(self) -> npt.NDArray[np.uint8]: ...
    @property
    def has_labels(self) -> bool: ...
    @property
    def source(self) -> Optional[npt.NDArray[np.uint8]]: ...
    @property
    def confidence(self) -> Optional[npt.NDArray[np.float32]]: ...
    def to_open3d(self) -> object: ...
    def __len__(self) -> int: ...

def device_info() -> str: ...
def backproject(
    rgb: npt.NDArray[np.uint8],
    depth: npt.NDArray[np.float32],
    camera: Camera,
    label: Optional[npt.NDArray[np.uint8]] = None,
) -> Cloud: ...
def splat(
    cloud: Cloud, cameras: Sequence[Camera], point_size: Optional[int] = None, cell: float = 0.05
) -> Tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.uint8], npt.NDArray[np.uint8]]: ...
def complete(
    rgb: npt.NDArray[np.uint8],
    depth: npt.NDArray[np.float32],
    camera: Camera,
    label: Optional[npt.NDArray[np.uint8]] = None,
    config: Optional[str] = None,
    planner: Optional[str] = None,
    max_views: Optional[int] = None,
    seed: int = 0,
    stages: Optional[str] = None,
    weights: Optional[str] = None,
    progress: Optional[Callable[[str], None]] = None,
    keep_flying_pixels: bool = False,
) -> Tuple[Cloud, str]: ...
def evaluate(pred: Cloud, gt: Cloud, region: Optional[Sequence[float]] = None) -> str: ...
def project(
    v: npt.NDArray[np.float32],
    s: npt.NDArray[np.float32],
    origin: Sequence[float],
    voxel_size: float,
    dims: Sequence[int],
    camera: Camera,
    far: float = 6.0,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def project_backward(
    v: npt.NDArray[np.float32],
    s: npt.NDArray[np.float32],
    origin: Sequence[float],
    voxel_size: float,
    dims: Sequence[int],
    camera: Camera,
    grad_depth: npt.NDArray[np.float32],
    grad_seg: Optional[npt.NDArray[np.float32]] = None,
    far: float = 6.0,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def read_rgb(path: str) -> npt.NDArray[np.uint8]: ...
def read_depth_units(path: str) -> npt.NDArray[np.uint16]: ...
def read_label(path: str) -> npt.NDArray[np.uint8]: ...
