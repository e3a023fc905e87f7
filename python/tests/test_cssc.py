"""The Python binding against the command line on the same inputs: the same clouds (byte for
byte), maps, metrics and projection outputs; shape and dtype errors; the projection's gradient
against finite differences; and the PyTorch wrapper where torch is installed.

The `cssc` binary comes from $CSSC_BIN, else target/release or target/debug of this checkout."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import cssc

ROOT = pathlib.Path(__file__).resolve().parents[2]


def binary():
    if os.environ.get("CSSC_BIN"):
        return os.environ["CSSC_BIN"]
    for p in [ROOT / "target/release/cssc", ROOT / "target/debug/cssc"]:
        if p.is_file():
            return str(p)
    pytest.skip("no cssc binary: build it (cargo build --release) or set CSSC_BIN")


def run(*args):
    r = subprocess.run([binary(), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """The demo room rendered at its input camera by `cssc render`, with 60k surface samples."""
    d = tmp_path_factory.mktemp("frame")
    cam = cssc.Camera.look_at([0.3, 1.6, 3.1], [-0.2, 0.7, -1.0])
    cam.to_json(d / "cam.json")
    run("render", ROOT / "scenes/demo_room.json", "--camera", d / "cam.json", "-o", d, "--points", 60000)
    return d


def images(d):
    cam = cssc.Camera.from_json(str(d / "cam.json"))
    return (
        cssc.read_rgb(d / "rgb.png"),
        cssc.read_depth(d / "depth.png"),
        cssc.read_label(d / "label.png"),
        cam,
    )


def test_device_and_camera(frame):
    info = cssc.Device().info()
    assert info["name"] and "max_storage_buffer_binding_size" in info["limits"]
    cam = cssc.Camera.from_json(str(frame / "cam.json"))
    m = cam.world_from_camera
    assert m.shape == (4, 4) and m.dtype == np.float32
    np.testing.assert_allclose(m[:3, 3], [0.3, 1.6, 3.1], atol=1e-6)
    back = cssc.Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, m)
    assert np.array_equal(back.world_from_camera, m)


def test_backproject_is_the_cli_cloud_byte_for_byte(frame, tmp_path):
    rgb, depth, label, cam = images(frame)
    run("backproject", "--rgb", frame / "rgb.png", "--depth", frame / "depth.png",
        "--label", frame / "label.png", "--camera", frame / "cam.json", "-o", tmp_path / "cli.ply")
    cloud = cssc.backproject(rgb, depth, cam, label)
    assert len(cloud) == int((depth > 0).sum()) and cloud.has_labels
    cloud.to_ply(str(tmp_path / "py.ply"))
    assert (tmp_path / "py.ply").read_bytes() == (tmp_path / "cli.ply").read_bytes()
    again = cssc.Cloud.from_ply(str(tmp_path / "cli.ply"))
    assert np.array_equal(again.points, cloud.points)
    assert np.array_equal(again.colors, cloud.colors)
    assert np.array_equal(again.labels, cloud.labels)
    made = cssc.Cloud(cloud.points, cloud.colors, cloud.labels)
    made.to_ply(str(tmp_path / "made.ply"))
    assert (tmp_path / "made.ply").read_bytes() == (tmp_path / "cli.ply").read_bytes()


@pytest.mark.parametrize("point_size", [None, 1, 3])
def test_splat_is_the_cli_splat(frame, tmp_path, point_size):
    cloud = cssc.Cloud.from_ply(str(frame / "points.ply"))
    cams = [cssc.Camera.from_json(str(frame / "cam.json")), cssc.Camera.look_at([1.5, 1.4, 2.0], [0.0, 0.8, -1.0])]
    maps = cssc.splat(cloud, cams, point_size=point_size)
    assert maps["rgb"].shape == (2, 480, 640, 3) and maps["depth"].dtype == np.float32
    for k, cam in enumerate(cams):
        cam.to_json(tmp_path / f"c{k}.json")
        extra = [] if point_size is None else ["--point-size", point_size]
        run("splat", frame / "points.ply", "--camera", tmp_path / f"c{k}.json", "-o", tmp_path / f"s{k}", *extra)
        d = tmp_path / f"s{k}"
        assert np.array_equal(maps["rgb"][k], cssc.read_rgb(d / "rgb.png"))
        assert np.array_equal(maps["label"][k], cssc.read_label(d / "label.png"))
        mm = cssc.read_depth(d / "depth.png").astype(np.float64)
        assert np.abs(maps["depth"][k] * 1000.0 - mm).max() <= 0.5 + 1e-3
        assert np.array_equal(maps["hole"][k] == 255, mm == 0)


def test_evaluate_is_cssc_eval_json(frame, tmp_path):
    rgb, depth, label, cam = images(frame)
    pred = cssc.backproject(rgb, depth, cam, label)
    pred.to_ply(str(tmp_path / "pred.ply"))
    gt = cssc.Cloud.from_ply(str(frame / "points.ply"))
    cli = json.loads(run("eval", tmp_path / "pred.ply", frame / "points.ply", "--json"))
    py = cssc.evaluate(pred, gt)
    assert py == cli
    region = (-2.0, 0.0, -3.0, 2.0, 2.5, 1.0)
    cli = json.loads(run("eval", tmp_path / "pred.ply", frame / "points.ply", "--json",
                         "--region=" + ",".join(map(str, region))))
    assert cssc.evaluate(pred, gt, region=region) == cli


def test_complete_is_the_cli_run(frame, tmp_path):
    rgb, depth, label, cam = images(frame)
    steps = []
    cloud, report = cssc.complete(rgb, depth, cam, label, planner="u5", max_views=2, progress=steps.append)
    run("complete", "--rgb", frame / "rgb.png", "--depth", frame / "depth.png", "--label", frame / "label.png",
        "--camera", frame / "cam.json", "-o", tmp_path / "out", "--config", "tiny", "--planner", "u5",
        "--max-views", "2")
    cloud.to_ply(str(tmp_path / "py.ply"))
    assert (tmp_path / "py.ply").read_bytes() == (tmp_path / "out/completed.ply").read_bytes()
    cli = json.loads((tmp_path / "out/report.json").read_text())
    for key in ["chosen_views", "stop_reason", "stages", "output_points", "input_points", "config"]:
        assert report[key] == cli[key], key
    assert len(steps) == len(report["steps"]) == 2
    assert [s["view"] for s in steps] == [s["view"] for s in report["steps"]]


def small_volume(seed=0, c=12):
    rng = np.random.default_rng(seed)
    grid = {"origin": [-1.0, -0.75, -1.0], "voxel_size": 0.25, "dims": [8, 6, 8]}
    V = rng.uniform(0.05, 0.9, size=(8, 6, 8)).astype(np.float32)
    S = rng.normal(size=(8, 6, 8, c)).astype(np.float32)
    cam = cssc.Camera.look_at([0.4, 0.5, 3.0], [0.0, 0.0, 0.0], width=32, height=24, f=30.0)
    return grid, V, S, cam


def test_project_is_cssc_project_and_its_gradient_the_finite_difference(tmp_path):
    grid, V, S, cam = small_volume()
    rng = np.random.default_rng(1)
    G = rng.normal(size=(24, 32)).astype(np.float32)
    GS = rng.normal(size=(24, 32, 12)).astype(np.float32)
    depth, seg = cssc.project(V, S, grid, cam)
    gv, gs = cssc.project_backward(V, S, grid, cam, G, GS)
    assert depth.shape == (24, 32) and seg.shape == (24, 32, 12) and gv.shape == V.shape
    (tmp_path / "grid.json").write_text(json.dumps(grid))
    cam.to_json(tmp_path / "cam.json")
    for name, a in [("V", V), ("S", S), ("G", G), ("GS", GS)]:
        np.save(tmp_path / f"{name}.npy", a)
    run("project", tmp_path / "V.npy", tmp_path / "S.npy", "--grid", tmp_path / "grid.json",
        "--camera", tmp_path / "cam.json", "-o", tmp_path / "out",
        "--grad-depth", tmp_path / "G.npy", "--grad-seg", tmp_path / "GS.npy")
    for mine, file in [(depth, "depth"), (seg, "seg")]:
        np.testing.assert_allclose(mine, np.load(tmp_path / f"out/{file}.npy"), rtol=0, atol=1e-6)
    # the backward pass sums with float atomics, whose order varies from run to run: 1e-6
    # relative (one float32 ulp is 1.2e-7)
    for mine, file in [(gv, "grad_v"), (gs, "grad_s")]:
        np.testing.assert_allclose(mine, np.load(tmp_path / f"out/{file}.npy"), rtol=1e-6, atol=1e-6)
    assert (depth < 6.0).sum() > 100, "the camera should see the volume"

    def loss(v, s):
        d, q = cssc.project(v, s, grid, cam)
        return float((G.astype(np.float64) * d).sum() + (GS.astype(np.float64) * q).sum())

    check_central_differences(lambda v: loss(v, S), V, gv)
    check_central_differences(lambda s: loss(V, s), S, gs)


def check_central_differences(f, x, grad, count=4, eps=1e-2):
    """`grad` against central differences of `f` at the `count` entries of `x` with the largest
    gradients (the forward is float32, hence eps 1e-2 and 5 %)."""
    for idx in np.argsort(-np.abs(grad).ravel())[:count]:
        i = np.unravel_index(idx, x.shape)
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        fd = (f(xp) - f(xm)) / (2 * eps)
        assert abs(fd - grad[i]) <= 0.05 * abs(grad[i]) + 1e-3, (i, fd, grad[i])


def test_bad_arguments_are_value_errors_naming_them(frame):
    rgb, depth, label, cam = images(frame)
    with pytest.raises(ValueError, match="rgb must be uint8, got float32"):
        cssc.backproject(rgb.astype(np.float32), depth, cam)
    with pytest.raises(ValueError, match=r"depth must have shape \(480, 640\)"):
        cssc.backproject(rgb, depth[:10], cam)
    with pytest.raises(ValueError, match="camera must be a cssc.Camera"):
        cssc.backproject(rgb, depth, "cam.json")
    with pytest.raises(ValueError, match="label holds class id 12"):
        cssc.backproject(rgb, depth, cam, np.full(depth.shape, 12, np.uint8))
    with pytest.raises(ValueError, match=r"points must have shape \(\*, 3\)"):
        cssc.Cloud(np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match="colors must be uint8"):
        cssc.Cloud(np.zeros((5, 3), np.float32), np.zeros((5, 3), np.float32))
    with pytest.raises(ValueError, match=r"cameras\[1\] is 32x24"):
        cssc.splat(cssc.Cloud(np.zeros((5, 3))), [cam, small_volume()[3]])
    grid, V, S, c = small_volume()
    with pytest.raises(ValueError, match=r"V must have shape \(8, 6, 8\)"):
        cssc.project(V[:4], S, grid, c)
    with pytest.raises(ValueError, match=r"grad_depth must have shape \(24, 32\)"):
        cssc.project_backward(V, S, grid, c, np.zeros((3, 3), np.float32))
    # engine errors: cssc.Error with the command line's one-line message
    with pytest.raises(cssc.Error, match="nothing.ply"):
        cssc.Cloud.from_ply("nothing.ply")
    with pytest.raises(cssc.Error, match="unknown planner|planner"):
        cssc.complete(rgb, depth, cam, label, planner="clever")
    with pytest.raises(cssc.Error, match="the depth image has no valid pixel"):
        cssc.complete(rgb, np.zeros_like(depth), cam, label)


def test_open3d_export_when_installed(frame):
    o3d = pytest.importorskip("open3d", reason="open3d is not installed")
    cloud = cssc.Cloud.from_ply(str(frame / "points.ply"))
    pc = cloud.to_open3d()
    assert isinstance(pc, o3d.geometry.PointCloud) and len(pc.points) == len(cloud)


def test_torch_wrapper_when_installed():
    torch = pytest.importorskip("torch", reason="torch is not installed: the wrapper is not checked")
    from cssc.torch import Project

    grid, V, S, cam = small_volume()
    v = torch.tensor(V, requires_grad=True)
    s = torch.tensor(S, requires_grad=True)
    depth, seg = Project.apply(v, s, grid, cam)
    rng = np.random.default_rng(2)
    G = rng.normal(size=depth.shape).astype(np.float32)
    GS = rng.normal(size=seg.shape).astype(np.float32)
    ((depth * torch.tensor(G)).sum() + (seg * torch.tensor(GS)).sum()).backward()
    gv, gs = cssc.project_backward(V, S, grid, cam, G, GS)
    np.testing.assert_allclose(v.grad.numpy(), gv, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(s.grad.numpy(), gs, rtol=1e-6, atol=1e-6)
    # gradcheck-style: autograd's gradient against central differences at a few voxels
    def loss(x):
        d, q = Project.apply(torch.tensor(x), torch.tensor(S), grid, cam)
        return float((d * torch.tensor(G)).sum() + (q * torch.tensor(GS)).sum())

    check_central_differences(loss, V, v.grad.numpy(), count=3)


def test_device_work_releases_the_gil(frame):
    """Another Python thread keeps running while a call works on the device (with the GIL held
    it could not take a single step until the call returned)."""
    import threading
    import time

    cloud = cssc.Cloud.from_ply(str(frame / "points.ply"))
    cams = [cssc.Camera.from_json(str(frame / "cam.json"))] * 20
    cssc.splat(cloud, cams)  # warm-up
    ticks, done = [], threading.Event()

    def count():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=count)
    th.start()
    time.sleep(0.01)
    t0 = time.perf_counter()
    cssc.splat(cloud, cams)
    t1 = time.perf_counter()
    done.set()
    th.join()
    inside = [t for t in ticks if t0 + 0.1 * (t1 - t0) < t < t0 + 0.8 * (t1 - t0)]
    assert t1 - t0 > 0.02, "the call is too short to tell"
    assert len(inside) >= 3, f"{len(inside)} steps of the other thread during a {1e3 * (t1 - t0):.0f} ms call"


def test_a_camera_without_a_pose_completes_in_the_floors_frame(frame, tmp_path):
    rgb, depth, label, cam = images(frame)
    bare = cssc.Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    assert not bare.has_pose and cam.has_pose
    cloud, report = cssc.complete(rgb, depth, bare, label, planner="u5", max_views=2)
    assert report["input"]["pose"] == "estimated from the depth"
    floor = report["input"]["estimate"]["floor"]
    # the true pose's up axis (world +Y in camera coordinates) and the floor's normal agree
    up = np.asarray(cam.world_from_camera, np.float64)[1, :3]
    assert np.degrees(np.arccos(np.clip(np.dot(up, floor["normal_camera"]), -1, 1))) < 3.0
    # which points are real: the observed ones first (source 0, confidence 1)
    assert cloud.source is not None and cloud.confidence is not None
    observed = cloud.source == 0
    assert observed.sum() == report["input_points"]
    assert np.all(cloud.confidence[observed] == 1.0)
    assert cloud.source.max() <= len(report["steps"])


def test_cameras_from_open3d_and_other_formats(tmp_path):
    (tmp_path / "o3d.json").write_text(
        '{"width": 64, "height": 48, "intrinsic_matrix": [50, 0, 0, 0, 51, 0, 32, 24, 1]}')
    c = cssc.Camera.from_open3d(str(tmp_path / "o3d.json"))
    assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (64, 48, 50.0, 51.0, 32.0, 24.0)
    assert not c.has_pose

    class Intrinsic:  # the attributes of open3d.camera.PinholeCameraIntrinsic
        width, height = 64, 48
        intrinsic_matrix = np.array([[50.0, 0, 32], [0, 51, 24], [0, 0, 1]])

    ext = np.eye(4)
    ext[:3, 3] = [0.0, -1.5, 0.0]  # world to camera: the camera 1.5 m up
    c = cssc.Camera.from_open3d(Intrinsic(), ext)
    assert c.has_pose and abs(np.asarray(c.world_from_camera)[1, 3] - 1.5) < 1e-6
    (tmp_path / "k.txt").write_text("50 0 32 0\n0 51 24 0\n0 0 1 0\n0 0 0 1\n")
    c = cssc.Camera.from_json(str(tmp_path / "k.txt"), size=(64, 48))
    assert (c.fx, c.cx) == (50.0, 32.0)
    with pytest.raises(cssc.Error, match="no image size"):
        cssc.Camera.from_json(str(tmp_path / "k.txt"))
    assert cssc.Camera.from_json("fr1").fx == pytest.approx(517.3)
