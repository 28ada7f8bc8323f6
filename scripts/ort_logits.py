#!/usr/bin/env python3
"""Run an ONNX policy in onnxruntime on observations from a JSON file; print its logits as JSON.

usage: ort_logits.py MODEL.onnx OBS.json
OBS.json: {"shape": [1, C, H, W], "observations": [[...flat floats...], ...]}
"""
import json
import sys

import numpy as np
import onnxruntime as ort


def main() -> None:
    model, obs_file = sys.argv[1], sys.argv[2]
    spec = json.load(open(obs_file))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    out = []
    for flat in spec["observations"]:
        x = np.asarray(flat, dtype=np.float32).reshape(spec["shape"])
        out.append([float(v) for v in sess.run(None, {name: x})[0].reshape(-1)])
    json.dump({"logits": out}, sys.stdout)


if __name__ == "__main__":
    main()
