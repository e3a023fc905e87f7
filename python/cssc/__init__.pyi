"""Type stubs of the `cssc` package."""

from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._cssc import Camera as Camera, Cloud as Cloud, Error as Error

class Device:
    def __init__(self) -> None: ...
    def info(self) -> Dict[str, Any]: ...

def read_rgb(path: str) -> npt.NDArray[np.uint8]: ...
def read_depth(path: str) -> npt.NDArray[np.uint16]: ...
def read_label(path: str) -> npt.NDArray[np.uint8]: ...
def backproject(
    rgb: npt.ArrayLike,
    depth: npt.ArrayLike,
    camera: Camera,
    label: Optional[npt.ArrayLike] = None,
    depth_scale: float = 1000.0,
) -> Cloud: ...
def splat(
    cloud: Cloud,
    cameras: Union[Camera, Sequence[Camera]],
    point_size: Optional[int] = None,
    cell: float = 0.05,
) -> Dict[str, npt.NDArray[Any]]: ...
def complete(
    rgb: npt.ArrayLike,
    depth: npt.ArrayLike,
    camera: Camera,
    label: Optional[npt.ArrayLike] = None,
    config: Optional[str] = "tiny",
    planner: Optional[str] = None,
    max_views: Optional[int] = None,
    depth_scale: float = 1000.0,
    seed: int = 0,
    stages: Optional[str] = None,
    weights: Optional[str] = None,
    progress: Optional[Callable[[Dict[str, Any]], None]] = None,
    keep_flying_pixels: bool = False,
) -> Tuple[Cloud, Dict[str, Any]]: ...
def evaluate(pred: Cloud, gt: Cloud, region: Optional[Sequence[float]] = None) -> Dict[str, Any]: ...
def project(
    V: npt.ArrayLike, S: npt.ArrayLike, grid: Dict[str, Any], camera: Camera, far: float = 6.0
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def project_backward(
    V: npt.ArrayLike,
    S: npt.ArrayLike,
    grid: Dict[str, Any],
    camera: Camera,
    grad_depth: npt.ArrayLike,
    grad_seg: Optional[npt.ArrayLike] = None,
    far: float = 6.0,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
