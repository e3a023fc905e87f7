//! `cssc._cssc`: the engine in-process for Python. Thin typed wrappers over the library; the
//! pure-Python package around it (`python/cssc/__init__.py`) checks shapes and dtypes and turns
//! the JSON reports into dicts.
//!
//! How it works: arrays come in as C-contiguous numpy arrays and are copied into the library's
//! types while the GIL is held; the device work then runs with the GIL released
//! (`Python::detach`); results are copied into new numpy arrays. Every call goes through
//! [`guarded`]: a library error becomes `cssc.Error` with the CLI's one-line message (a GPU fault
//! preferred over its consequences) and a panic becomes `cssc.Error` too, never crossing the
//! boundary.

use cssc::camera::Camera as RsCamera;
use cssc::cloud::PointCloud;
use cssc::complete::Input;
use cssc::eval::{self, Backend, Region};
use cssc::formats::ply;
use cssc::formats::png::{self, DepthImage, LabelImage, RgbImage};
use cssc::gpu::GpuContext;
use cssc::method::Spec;
use cssc::parse_choice;
use cssc::render::backproject::{backproject as rs_backproject, RgbdInput};
use cssc::render::splat::{self as rs_splat, Footprint};
use cssc::volume::{project as proj, Grid};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::prelude::*;
use std::path::PathBuf;

create_exception!(
    _cssc,
    Error,
    pyo3::exceptions::PyRuntimeError,
    "An error of the cssc engine (the CLI's one-line message)."
);

/// Run `f`, turning its error or panic into `cssc.Error`.
fn guarded<T>(f: impl FnOnce() -> anyhow::Result<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Error::new_err(cssc::gpu::fault::error_line(&e))),
        Err(p) => {
            let what = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(Error::new_err(format!("cssc internal error: {what}")))
        }
    }
}

fn ctx() -> anyhow::Result<&'static GpuContext> {
    GpuContext::shared()
}

/// The contents and shape of a contiguous array.
fn take<T: numpy::Element + Copy>(
    a: &PyReadonlyArrayDyn<'_, T>,
    what: &str,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let data = a
        .as_slice()
        .map_err(|_| {
            pyo3::exceptions::PyValueError::new_err(format!("{what} must be C-contiguous"))
        })?
        .to_vec();
    Ok((data, a.shape().to_vec()))
}

fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, v).reshape(shape.to_vec())
}

/// A pinhole camera (SPEC.md conventions).
#[pyclass(module = "cssc", name = "Camera")]
#[derive(Clone)]
pub struct Camera {
    pub inner: RsCamera,
    /// Whether `inner`'s pose was given (else `cssc.complete` finds it from the depth).
    pub posed: bool,
}

#[pymethods]
impl Camera {
    /// A pinhole camera; without `world_from_camera` (camera to world, 4x4) it has no pose,
    /// and `cssc.complete` finds one from the depth (the floor and the walls).
    #[new]
    #[pyo3(signature = (width, height, fx, fy, cx, cy, world_from_camera=None))]
    fn new(
        width: u32,
        height: u32,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        world_from_camera: Option<PyReadonlyArrayDyn<'_, f32>>,
    ) -> PyResult<Self> {
        let m = world_from_camera
            .map(|w| take(&w, "world_from_camera"))
            .transpose()?;
        guarded(|| {
            let pose = match &m {
                Some((m, _)) => {
                    let rows: [f32; 16] = m
                        .as_slice()
                        .try_into()
                        .map_err(|_| anyhow::anyhow!("world_from_camera must be 4x4"))?;
                    glam::Mat4::from_cols_array(&rows).transpose()
                }
                None => glam::Mat4::IDENTITY,
            };
            let inner = RsCamera {
                width,
                height,
                fx,
                fy,
                cx,
                cy,
                world_from_camera: pose,
            };
            inner.validate("camera")?;
            Ok(Camera {
                inner,
                posed: m.is_some(),
            })
        })
    }

    /// Read a camera file of any format `cssc complete --camera` reads (SPEC.md's JSON, its
    /// pose optional; Open3D's intrinsics or parameters JSON; ScanNet's intrinsic text matrix,
    /// given `size`), or a TUM camera by name (`fr1`, `fr2`, `fr3`).
    #[staticmethod]
    #[pyo3(signature = (path, size=None))]
    fn from_json(path: PathBuf, size: Option<(u32, u32)>) -> PyResult<Self> {
        guarded(|| from_file(&path.display().to_string(), size))
    }

    /// A camera from Open3D: a `PinholeCameraIntrinsic` (its width, height and intrinsic
    /// matrix), or the path of its JSON; `extrinsic` (world to camera, 4x4, as Open3D keeps it)
    /// gives the pose, else it has none.
    #[staticmethod]
    #[pyo3(signature = (intrinsic, extrinsic=None))]
    fn from_open3d(
        intrinsic: &Bound<'_, PyAny>,
        extrinsic: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<Self> {
        let mut cam = if let Ok(path) = intrinsic.extract::<PathBuf>() {
            guarded(|| from_file(&path.display().to_string(), None))?
        } else {
            let width: u32 = intrinsic.getattr("width")?.extract()?;
            let height: u32 = intrinsic.getattr("height")?.extract()?;
            let k = intrinsic.getattr("intrinsic_matrix")?;
            let k: Vec<f64> = k
                .call_method0("flatten")?
                .call_method0("tolist")?
                .extract()?;
            if k.len() != 9 {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "intrinsic.intrinsic_matrix must be 3x3",
                ));
            }
            let inner = RsCamera {
                width,
                height,
                fx: k[0] as f32,
                fy: k[4] as f32,
                cx: k[2] as f32,
                cy: k[5] as f32,
                world_from_camera: glam::Mat4::IDENTITY,
            };
            guarded(|| inner.validate("Open3D intrinsic"))?;
            Camera {
                inner,
                posed: false,
            }
        };
        if let Some(e) = extrinsic {
            let (m, shape) = take(&e, "extrinsic")?;
            if shape != [4, 4] {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "extrinsic must be 4x4, got {shape:?}"
                )));
            }
            let rows: Vec<f32> = m.iter().map(|&x| x as f32).collect();
            let camera_from_world =
                glam::Mat4::from_cols_array(&rows.try_into().expect("16 numbers")).transpose();
            cam.inner.world_from_camera = camera_from_world.inverse();
            guarded(|| cam.inner.validate("Open3D extrinsic"))?;
            cam.posed = true;
        }
        Ok(cam)
    }

    /// Whether the camera carries a pose.
    #[getter]
    fn has_pose(&self) -> bool {
        self.posed
    }

    /// A camera at `eye` looking at `target` (world Y up, OpenCV axes), `width` x `height`
    /// pixels, principal point at the centre, focal length `f` in pixels (default: the
    /// SSCNet/NYU camera's field of view at this width).
    #[staticmethod]
    #[pyo3(signature = (eye, target, width=640, height=480, f=None))]
    fn look_at(
        eye: [f32; 3],
        target: [f32; 3],
        width: u32,
        height: u32,
        f: Option<f32>,
    ) -> PyResult<Self> {
        guarded(|| {
            let f = f.unwrap_or(cssc::camera::DEFAULT_F * width as f32 / 640.0);
            let intr = cssc::camera::Intrinsics::centred(width, height, f);
            Ok(Camera {
                inner: RsCamera::look_at(
                    glam::Vec3::from(eye),
                    glam::Vec3::from(target),
                    glam::Vec3::Y,
                    intr,
                )?,
                posed: true,
            })
        })
    }

    /// Write this camera as a JSON file.
    fn to_json(&self, path: PathBuf) -> PyResult<()> {
        guarded(|| self.inner.save(&path))
    }

    #[getter]
    fn width(&self) -> u32 {
        self.inner.width
    }
    #[getter]
    fn height(&self) -> u32 {
        self.inner.height
    }
    #[getter]
    fn fx(&self) -> f32 {
        self.inner.fx
    }
    #[getter]
    fn fy(&self) -> f32 {
        self.inner.fy
    }
    #[getter]
    fn cx(&self) -> f32 {
        self.inner.cx
    }
    #[getter]
    fn cy(&self) -> f32 {
        self.inner.cy
    }
    /// The camera-to-world transform, (4, 4) float32, row-major.
    #[getter]
    fn world_from_camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let m = self
            .inner
            .world_from_camera
            .transpose()
            .to_cols_array()
            .to_vec();
        array(py, m, &[4, 4])
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Camera({}x{}, fx={}, fy={}, cx={}, cy={}, at {:?})",
            c.width,
            c.height,
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.position().to_array()
        )
    }
}

/// A colored, labeled point cloud.
#[pyclass(module = "cssc", name = "Cloud")]
#[derive(Clone)]
pub struct Cloud {
    pub inner: PointCloud,
}

/// A camera from any camera file or TUM name ([`cssc::frame::camera`]); `size` for the formats
/// that do not give one.
fn from_file(spec: &str, size: Option<(u32, u32)>) -> anyhow::Result<Camera> {
    let f = cssc::frame::camera::read(spec)?;
    let (width, height) = f.pinhole.size.or(size).ok_or_else(|| {
        anyhow::anyhow!(
            "{spec}: the camera file ({}) gives no image size: pass size=(width, height)",
            f.format
        )
    })?;
    let inner = RsCamera {
        width,
        height,
        fx: f.pinhole.fx,
        fy: f.pinhole.fy,
        cx: f.pinhole.cx,
        cy: f.pinhole.cy,
        world_from_camera: f.pose.unwrap_or(glam::Mat4::IDENTITY),
    };
    inner.validate(spec)?;
    Ok(Camera {
        inner,
        posed: f.pose.is_some(),
    })
}

/// `x` as a contiguous array of `T` of `shape` (`None`: any size), converted from another dtype
/// only when its kind is in `kinds`; a `ValueError` naming `name` otherwise.
fn arg<T: numpy::Element + Copy>(
    x: &Bound<'_, PyAny>,
    name: &str,
    shape: &[Option<usize>],
    kinds: &str,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let py = x.py();
    let np = py.import("numpy")?;
    let mut a = np.call_method1("asarray", (x,))?;
    let want = numpy::dtype::<T>(py);
    let have = a.getattr("dtype")?;
    if !have.eq(&want)? {
        let kind: String = have.getattr("kind")?.extract()?;
        if !kinds.contains(kind.as_str()) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "{name} must be {}, got {}",
                want.getattr("name")?,
                have.getattr("name")?
            )));
        }
        a = a.call_method1("astype", (want,))?;
    }
    let a = np.call_method1("ascontiguousarray", (a,))?;
    let got: Vec<usize> = a.getattr("shape")?.extract()?;
    if got.len() != shape.len()
        || shape
            .iter()
            .zip(&got)
            .any(|(w, g)| w.is_some_and(|w| w != *g))
    {
        let want: Vec<String> = shape
            .iter()
            .map(|w| w.map_or("*".to_string(), |w| w.to_string()))
            .collect();
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{name} must have shape ({}), got {got:?}",
            want.join(", ")
        )));
    }
    let arr = a.cast::<PyArrayDyn<T>>()?.readonly();
    take(&arr, name)
}

#[pymethods]
impl Cloud {
    /// A cloud of `points` (N, 3) meters, `colors` (N, 3) uint8 (default gray) and optional
    /// `labels` (N,) uint8 class ids 0..11.
    #[new]
    #[pyo3(signature = (points, colors=None, labels=None))]
    fn new(
        points: &Bound<'_, PyAny>,
        colors: Option<&Bound<'_, PyAny>>,
        labels: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (p, shape) = arg::<f32>(points, "points", &[None, Some(3)], "fiu")?;
        let n = shape[0];
        let c = match colors {
            Some(c) => arg::<u8>(c, "colors", &[Some(n), Some(3)], "")?.0,
            None => vec![128; 3 * n],
        };
        let l = labels
            .map(|l| arg::<u8>(l, "labels", &[Some(n)], ""))
            .transpose()?;
        if let Some((l, _)) = &l {
            if let Some(&m) = l.iter().max().filter(|&&m| m > 11) {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "labels holds class id {m}; ids are 0..11"
                )));
            }
        }
        let mut inner = PointCloud::with_capacity(n);
        for i in 0..n {
            let lab = l.as_ref().map_or(0, |l| l.0[i]);
            inner.push(
                [p[3 * i], p[3 * i + 1], p[3 * i + 2]],
                [c[3 * i], c[3 * i + 1], c[3 * i + 2]],
                lab,
            );
        }
        inner.has_labels = l.is_some();
        Ok(Cloud { inner })
    }

    /// Read a PLY file (ascii or binary).
    #[staticmethod]
    fn from_ply(path: PathBuf) -> PyResult<Self> {
        guarded(|| {
            Ok(Cloud {
                inner: ply::read(&path)?,
            })
        })
    }

    /// Write binary little-endian PLY (SPEC.md properties).
    fn to_ply(&self, path: PathBuf) -> PyResult<()> {
        guarded(|| ply::write(&path, &self.inner))
    }

    /// (N, 3) float32 positions, meters.
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let v: Vec<f32> = self.inner.positions.iter().flatten().copied().collect();
        array(py, v, &[self.inner.len(), 3])
    }

    /// (N, 3) uint8 sRGB colors.
    #[getter]
    fn colors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let v: Vec<u8> = self.inner.colors.iter().flatten().copied().collect();
        array(py, v, &[self.inner.len(), 3])
    }

    /// (N,) uint8 class ids (zeros when the cloud has no labels).
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        array(py, self.inner.labels.clone(), &[self.inner.len()])
    }

    #[getter]
    fn has_labels(&self) -> bool {
        self.inner.has_labels
    }

    /// (N,) uint8: 0 for observed points, k for those filled at step k of a completion; None
    /// where the cloud does not carry it.
    #[getter]
    fn source<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<u8>>>> {
        if !self.inner.has_sources() {
            return Ok(None);
        }
        array(py, self.inner.source.clone(), &[self.inner.len()]).map(Some)
    }

    /// (N,) float32: 1 for observed points, the class probability of the pixel a filled point
    /// came from; None where the cloud does not carry it.
    #[getter]
    fn confidence<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f32>>>> {
        if !self.inner.has_sources() {
            return Ok(None);
        }
        array(py, self.inner.confidence.clone(), &[self.inner.len()]).map(Some)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// This cloud as an `open3d.geometry.PointCloud` (colors in 0..1; labels are dropped).
    fn to_open3d<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let o3d = py.import("open3d").map_err(|_| {
            pyo3::exceptions::PyImportError::new_err("to_open3d needs open3d (pip install open3d)")
        })?;
        let n = self.inner.len();
        let p: Vec<f64> = self
            .inner
            .positions
            .iter()
            .flatten()
            .map(|&x| x as f64)
            .collect();
        let c: Vec<f64> = self
            .inner
            .colors
            .iter()
            .flatten()
            .map(|&x| x as f64 / 255.0)
            .collect();
        let v3 = o3d.getattr("utility")?.getattr("Vector3dVector")?;
        let pc = o3d.getattr("geometry")?.getattr("PointCloud")?.call0()?;
        pc.setattr("points", v3.call1((array(py, p, &[n, 3])?,))?)?;
        pc.setattr("colors", v3.call1((array(py, c, &[n, 3])?,))?)?;
        Ok(pc)
    }

    fn __repr__(&self) -> String {
        format!(
            "Cloud({} points{})",
            self.inner.len(),
            if self.inner.has_labels {
                ", labeled"
            } else {
                ""
            }
        )
    }
}

/// The adapter in use, as JSON (`cssc info --json`).
#[pyfunction]
fn device_info(py: Python<'_>) -> PyResult<String> {
    py.detach(|| guarded(|| Ok(ctx()?.describe_json().to_string())))
}

fn frame(
    rgb: &PyReadonlyArrayDyn<'_, u8>,
    depth: &PyReadonlyArrayDyn<'_, f32>,
    label: Option<&PyReadonlyArrayDyn<'_, u8>>,
) -> PyResult<(RgbImage, DepthImage, Option<LabelImage>)> {
    let (c, shape) = take(rgb, "rgb")?;
    let (d, dshape) = take(depth, "depth")?;
    if shape.len() != 3 || shape[2] != 3 || dshape != shape[..2] {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "rgb must be (H, W, 3) and depth (H, W), got {shape:?} and {dshape:?}"
        )));
    }
    let (h, w) = (shape[0] as u32, shape[1] as u32);
    let rgb = RgbImage {
        width: w,
        height: h,
        data: c.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
    };
    let depth = DepthImage {
        width: w,
        height: h,
        data: d,
    };
    let label = label.map(|l| take(l, "label")).transpose()?;
    if let Some((_, lshape)) = &label {
        if *lshape != shape[..2] {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "label must be (H, W) = {:?}, got {lshape:?}",
                &shape[..2]
            )));
        }
    }
    let label = label.map(|(data, _)| LabelImage {
        width: w,
        height: h,
        data,
    });
    Ok((rgb, depth, label))
}

/// Back-project an RGB-D frame (depth in meters, 0 = missing) into a cloud.
#[pyfunction]
#[pyo3(signature = (rgb, depth, camera, label=None))]
fn backproject(
    py: Python<'_>,
    rgb: PyReadonlyArrayDyn<'_, u8>,
    depth: PyReadonlyArrayDyn<'_, f32>,
    camera: &Camera,
    label: Option<PyReadonlyArrayDyn<'_, u8>>,
) -> PyResult<Cloud> {
    let (rgb, depth, label) = frame(&rgb, &depth, label.as_ref())?;
    let cam = camera.inner;
    py.detach(|| {
        guarded(|| {
            let inp = RgbdInput {
                depth: &depth,
                rgb: Some(&rgb),
                label: label.as_ref(),
                mask: None,
            };
            Ok(Cloud {
                inner: rs_backproject(ctx()?, &inp, &cam)?,
            })
        })
    })
}

type Maps<'py> = (
    Bound<'py, PyArrayDyn<u8>>,
    Bound<'py, PyArrayDyn<f32>>,
    Bound<'py, PyArrayDyn<u8>>,
    Bound<'py, PyArrayDyn<u8>>,
);

/// Splat a cloud into cameras of one size: (rgb, depth, label, hole) stacked over the cameras.
#[pyfunction]
#[pyo3(signature = (cloud, cameras, point_size=None, cell=0.05))]
fn splat<'py>(
    py: Python<'py>,
    cloud: &Cloud,
    cameras: Vec<Camera>,
    point_size: Option<u32>,
    cell: f32,
) -> PyResult<Maps<'py>> {
    let cams: Vec<RsCamera> = cameras.iter().map(|c| c.inner).collect();
    if cams.is_empty()
        || cams
            .iter()
            .any(|c| (c.width, c.height) != (cams[0].width, cams[0].height))
    {
        return Err(pyo3::exceptions::PyValueError::new_err(
            "cameras must be one or more cameras of one size",
        ));
    }
    let fp = match point_size {
        Some(s) => Footprint::Square(s),
        None => Footprint::Adaptive(rs_splat::Adaptive {
            cell,
            ..Default::default()
        }),
    };
    let cloud = &cloud.inner;
    let maps = py.detach(|| guarded(|| rs_splat::splat_cloud(ctx()?, cloud, &cams, &fp)))?;
    let (b, h, w) = (cams.len(), cams[0].height as usize, cams[0].width as usize);
    let mut rgb = Vec::with_capacity(b * h * w * 3);
    let mut depth = Vec::with_capacity(b * h * w);
    let mut label = Vec::with_capacity(b * h * w);
    let mut hole = Vec::with_capacity(b * h * w);
    for m in &maps {
        rgb.extend(m.rgb.iter().flatten());
        depth.extend(&m.depth);
        label.extend(&m.label);
        hole.extend(m.hole_mask());
    }
    Ok((
        array(py, rgb, &[b, h, w, 3])?,
        array(py, depth, &[b, h, w])?,
        array(py, label, &[b, h, w])?,
        array(py, hole, &[b, h, w])?,
    ))
}

/// Seconds per call of the Rust splat of `cloud` into `cameras` (`repeats` calls, maps read
/// back to host vectors, no numpy): the reference the Python call's overhead is measured
/// against (`python/examples/splat_overhead.py`).
#[pyfunction]
fn time_splat_in_rust(
    py: Python<'_>,
    cloud: &Cloud,
    cameras: Vec<Camera>,
    repeats: usize,
) -> PyResult<f64> {
    let cams: Vec<RsCamera> = cameras.iter().map(|c| c.inner).collect();
    let fp = Footprint::Adaptive(rs_splat::Adaptive::default());
    let cloud = &cloud.inner;
    py.detach(|| {
        guarded(|| {
            let t = std::time::Instant::now();
            for _ in 0..repeats.max(1) {
                std::hint::black_box(rs_splat::splat_cloud(ctx()?, cloud, &cams, &fp)?);
            }
            Ok(t.elapsed().as_secs_f64() / repeats.max(1) as f64)
        })
    })
}

/// The method on one frame: (completed cloud, report JSON). `progress(step_json)` is called
/// after every step.
#[pyfunction]
#[pyo3(signature = (rgb, depth, camera, label=None, config=None, planner=None, max_views=None, seed=0, stages=None, weights=None, progress=None, keep_flying_pixels=false))]
#[allow(clippy::too_many_arguments)]
fn complete(
    py: Python<'_>,
    rgb: PyReadonlyArrayDyn<'_, u8>,
    depth: PyReadonlyArrayDyn<'_, f32>,
    camera: &Camera,
    label: Option<PyReadonlyArrayDyn<'_, u8>>,
    config: Option<String>,
    planner: Option<String>,
    max_views: Option<usize>,
    seed: u64,
    stages: Option<String>,
    weights: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
    keep_flying_pixels: bool,
) -> PyResult<(Cloud, String)> {
    let (rgb, mut depth, label) = frame(&rgb, &depth, label.as_ref())?;
    // as `cssc complete` reads a frame: 0, NaN and infinities missing, flying pixels dropped
    let mut missing = 0;
    for d in &mut depth.data {
        if !(d.is_finite() && *d > 0.0) {
            *d = 0.0;
            missing += 1;
        }
    }
    let flying = if keep_flying_pixels {
        0
    } else {
        cssc::frame::depth::drop_flying(&mut depth)
    };
    let posed = camera.posed;
    let mut camera = camera.inner;
    let spec = guarded(|| {
        Ok(Spec {
            config: config.map(|s| parse_choice("config", &s)).transpose()?,
            planner: planner.map(|s| parse_choice("planner", &s)).transpose()?,
            seed,
            max_views,
            stages: stages.map(|s| parse_choice("stages", &s)).transpose()?,
            weights,
        })
    })?;
    let mut callback_error: Option<PyErr> = None;
    let out = py.detach(|| {
        guarded(|| {
            let ctx = ctx()?;
            let cfg = spec.config(ctx);
            // a camera without a pose: the upright frame of the floor and the walls
            let estimate = if posed {
                None
            } else {
                let pinhole = cssc::frame::camera::Pinhole {
                    fx: camera.fx,
                    fy: camera.fy,
                    cx: camera.cx,
                    cy: camera.cy,
                    size: Some((camera.width, camera.height)),
                };
                let e = cssc::frame::pose::estimate(&depth, &pinhole, label.as_ref())?;
                camera.world_from_camera = e.world_from_camera;
                Some(e)
            };
            let input = Input { rgb, depth, camera };
            let c = spec.run(
                ctx,
                &cfg,
                &input,
                label,
                None,
                |_| {},
                |step| {
                    if let (Some(cb), None) = (&progress, &callback_error) {
                        let json = serde_json::to_string(step).unwrap_or_default();
                        Python::attach(|py| {
                            if let Err(e) = cb.call1(py, (json,)) {
                                callback_error = Some(e);
                            }
                        });
                    }
                },
            )?;
            let mut report = cssc::complete::report::json_of(&c);
            report["input"] = serde_json::json!({
                "pose": if posed { "given" } else { "estimated from the depth" },
                "world_from_camera": camera.world_from_camera.transpose().to_cols_array(),
                "estimate": estimate.map(|e| e.to_json()),
                "depth_missing_pixels": missing,
                "flying_pixels_dropped": flying,
            });
            Ok((Cloud { inner: c.cloud }, report.to_string()))
        })
    });
    if let Some(e) = callback_error {
        return Err(e);
    }
    out
}

/// `cssc eval --json` of `pred` against `gt` (region: x0, y0, z0, x1, y1, z1).
#[pyfunction]
#[pyo3(signature = (pred, gt, region=None))]
fn evaluate(
    py: Python<'_>,
    pred: &Cloud,
    gt: &Cloud,
    region: Option<[f64; 6]>,
) -> PyResult<String> {
    let (pred, gt) = (&pred.inner, &gt.inner);
    py.detach(|| {
        guarded(|| {
            let region = region
                .map(|r| Region::parse(&r.map(|x| x.to_string()).join(",")))
                .transpose()?;
            let m = eval::evaluate(pred, gt, region, Backend::fastest(ctx()?))?;
            Ok(m.to_json().to_string())
        })
    })
}

fn grid_of(origin: [f32; 3], voxel_size: f32, dims: [u32; 3]) -> anyhow::Result<Grid> {
    let g = Grid {
        origin,
        voxel_size,
        dims,
    };
    g.validate("grid")?;
    Ok(g)
}

/// The class count of an (X, Y, Z, C) volume.
fn channels(shape: &[usize]) -> PyResult<usize> {
    match shape {
        [_, _, _, c] => Ok(*c),
        _ => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "S must have shape (X, Y, Z, C), got {shape:?}"
        ))),
    }
}

type Pair<'py> = (Bound<'py, PyArrayDyn<f32>>, Bound<'py, PyArrayDyn<f32>>);

/// The projection layer forward: (depth (H, W), seg (H, W, C)).
#[pyfunction]
#[pyo3(signature = (v, s, origin, voxel_size, dims, camera, far=6.0))]
#[allow(clippy::too_many_arguments)]
fn project<'py>(
    py: Python<'py>,
    v: PyReadonlyArrayDyn<'_, f32>,
    s: PyReadonlyArrayDyn<'_, f32>,
    origin: [f32; 3],
    voxel_size: f32,
    dims: [u32; 3],
    camera: &Camera,
    far: f32,
) -> PyResult<Pair<'py>> {
    let (v, _) = take(&v, "V")?;
    let (s, sshape) = take(&s, "S")?;
    let c = channels(&sshape)?;
    let cam = camera.inner;
    let m = py.detach(|| {
        guarded(|| {
            let grid = grid_of(origin, voxel_size, dims)?;
            let vol = proj::Volume {
                grid: &grid,
                v: &v,
                s: &s,
                channels: c,
            };
            vol.validate()?;
            Ok(proj::forward(ctx()?, &vol, &[cam], far)?.remove(0))
        })
    })?;
    let (h, w) = (cam.height as usize, cam.width as usize);
    Ok((array(py, m.depth, &[h, w])?, array(py, m.seg, &[h, w, c])?))
}

/// The projection layer backward: (dL/dV (X, Y, Z), dL/dS (X, Y, Z, C)).
#[pyfunction]
#[pyo3(signature = (v, s, origin, voxel_size, dims, camera, grad_depth, grad_seg=None, far=6.0))]
#[allow(clippy::too_many_arguments)]
fn project_backward<'py>(
    py: Python<'py>,
    v: PyReadonlyArrayDyn<'_, f32>,
    s: PyReadonlyArrayDyn<'_, f32>,
    origin: [f32; 3],
    voxel_size: f32,
    dims: [u32; 3],
    camera: &Camera,
    grad_depth: PyReadonlyArrayDyn<'_, f32>,
    grad_seg: Option<PyReadonlyArrayDyn<'_, f32>>,
    far: f32,
) -> PyResult<Pair<'py>> {
    let (v, vshape) = take(&v, "V")?;
    let (s, sshape) = take(&s, "S")?;
    let (gd, _) = take(&grad_depth, "grad_depth")?;
    let gs = grad_seg.as_ref().map(|g| take(g, "grad_seg")).transpose()?;
    let c = channels(&sshape)?;
    let cam = camera.inner;
    let (gv, gsv) = py.detach(|| {
        guarded(|| {
            let grid = grid_of(origin, voxel_size, dims)?;
            let vol = proj::Volume {
                grid: &grid,
                v: &v,
                s: &s,
                channels: c,
            };
            let gs = gs.map(|g| vec![g.0]);
            proj::backward(ctx()?, &vol, &[cam], far, &[gd], gs.as_deref())
        })
    })?;
    Ok((array(py, gv, &vshape)?, array(py, gsv, &sshape)?))
}

/// An 8-bit RGB PNG as (H, W, 3) uint8.
#[pyfunction]
fn read_rgb<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let im = guarded(|| png::read_rgb(&path))?;
    let (h, w) = (im.height as usize, im.width as usize);
    array(py, im.data.into_iter().flatten().collect(), &[h, w, 3])
}

/// A 16-bit depth PNG as (H, W) uint16 depth units.
#[pyfunction]
fn read_depth_units<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArrayDyn<u16>>> {
    // scale 1: the values are the stored units exactly (u16 fits f32)
    let im = guarded(|| png::read_depth(&path, 1.0))?;
    let (h, w) = (im.height as usize, im.width as usize);
    array(py, im.data.iter().map(|&d| d as u16).collect(), &[h, w])
}

/// An 8-bit label PNG as (H, W) uint8 class ids.
#[pyfunction]
fn read_label<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let im = guarded(|| png::read_label(&path))?;
    let (h, w) = (im.height as usize, im.width as usize);
    array(py, im.data, &[h, w])
}

#[pymodule]
fn _cssc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<Error>())?;
    m.add_class::<Camera>()?;
    m.add_class::<Cloud>()?;
    m.add_function(wrap_pyfunction!(device_info, m)?)?;
    m.add_function(wrap_pyfunction!(backproject, m)?)?;
    m.add_function(wrap_pyfunction!(splat, m)?)?;
    m.add_function(wrap_pyfunction!(complete, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(project, m)?)?;
    m.add_function(wrap_pyfunction!(project_backward, m)?)?;
    m.add_function(wrap_pyfunction!(time_splat_in_rust, m)?)?;
    m.add_function(wrap_pyfunction!(read_rgb, m)?)?;
    m.add_function(wrap_pyfunction!(read_depth_units, m)?)?;
    m.add_function(wrap_pyfunction!(read_label, m)?)?;
    Ok(())
}
