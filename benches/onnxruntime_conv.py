#!/usr/bin/env python3
"""Reference timings for `cssc bench --filter conv`: the same convolution shapes through
onnxruntime's CPU execution provider (2 threads by default), forward only, one JSON object a line
like `cssc bench --json`. Needs `pip install onnxruntime onnx numpy`.

    python3 benches/onnxruntime_conv.py [--threads 2] [--runs 5]
"""
import argparse, json, time
import numpy as np
import onnx
from onnx import helper, TensorProto
import onnxruntime as ort

# (name, dims, in, out, kernel, stride, pad, dilation, input extent) as in src/nn/bench.rs
SHAPES = [
    ("conv2d_3x3_64_160x120", 2, 64, 64, 3, 1, 1, 1, (120, 160)),
    ("conv2d_7x7s2_8to64_640x480", 2, 8, 64, 7, 2, 3, 1, (480, 640)),
    ("conv3d_3x3x3_32_60x36x60", 3, 32, 32, 3, 1, 1, 1, (60, 36, 60)),
    ("conv3d_3x3x3_dil2_64_60x36x60", 3, 64, 64, 3, 1, 2, 2, (60, 36, 60)),
]


def model(d, ci, co, k, s, p, dl, ext):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, ci, *ext])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, None)
    rng = np.random.default_rng(7)
    w = rng.uniform(-0.1, 0.1, size=(co, ci) + (k,) * d).astype(np.float32)
    b = rng.uniform(-0.1, 0.1, size=(co,)).astype(np.float32)
    node = helper.make_node("Conv", ["x", "w", "b"], ["y"], kernel_shape=[k] * d, strides=[s] * d,
                            pads=[p] * (2 * d), dilations=[dl] * d)
    g = helper.make_graph([node], "conv", [x], [y], [
        helper.make_tensor("w", TensorProto.FLOAT, w.shape, w.flatten()),
        helper.make_tensor("b", TensorProto.FLOAT, b.shape, b)])
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    for name, d, ci, co, k, s, p, dl, ext in SHAPES:
        so = ort.SessionOptions()
        so.intra_op_num_threads = a.threads
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(model(d, ci, co, k, s, p, dl, ext).SerializeToString(), so,
                                    providers=["CPUExecutionProvider"])
        x = np.random.default_rng(1).uniform(-1, 1, size=(1, ci, *ext)).astype(np.float32)
        y = sess.run(None, {"x": x})[0]
        t = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            sess.run(None, {"x": x})
            t.append((time.perf_counter() - t0) * 1e3)
        ms = sorted(t)[len(t) // 2]
        flops = 2.0 * co * ci * k ** d * np.prod(y.shape[2:])
        print(json.dumps({"kernel": name, "pass": "forward", "ms": ms, "gflops": flops / ms / 1e6,
                          "provider": "onnxruntime-cpu", "threads": a.threads}))


if __name__ == "__main__":
    main()
