#!/usr/bin/env python3
"""Time onnxruntime (CPU, batch 1) on ONNX policy files, 1 and 2 threads: mean ms per decision.

usage: python3 scripts/bench_ort.py MODEL.onnx [...]   (pip install onnxruntime numpy)
"""
import sys
import time

import numpy as np
import onnxruntime as ort


def bench(path: str, threads: int) -> float:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    x = np.zeros([d if isinstance(d, int) else 1 for d in inp.shape], dtype=np.float32)
    for _ in range(50):
        sess.run(None, {inp.name: x})
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < 2.0:
        sess.run(None, {inp.name: x})
        n += 1
    return (time.perf_counter() - start) / n * 1000.0


for p in sys.argv[1:]:
    print(f"{p}: onnxruntime {bench(p, 1):.4f} ms (1 thread), {bench(p, 2):.4f} ms (2 threads)")
