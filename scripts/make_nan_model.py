"""Writes tests/models/nan-logits.onnx: a policy with the routers' contract (input [1,3,5,5],
outputs 4 action logits and a value) whose weights are NaN, for the hostile-input test that a
model giving non-finite logits is refused with a clear error. Needs `pip install onnx`."""
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

x = helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 3, 5, 5])
logits = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 4])
value = helper.make_tensor_value_info("value", TensorProto.FLOAT, [1, 1])
w = numpy_helper.from_array(np.full((75, 4), np.nan, dtype=np.float32), "w")
v = numpy_helper.from_array(np.zeros((75, 1), dtype=np.float32), "v")
shape = numpy_helper.from_array(np.array([1, 75], dtype=np.int64), "shape")
nodes = [
    helper.make_node("Reshape", ["obs", "shape"], ["flat"]),
    helper.make_node("MatMul", ["flat", "w"], ["logits"]),
    helper.make_node("MatMul", ["flat", "v"], ["value"]),
]
graph = helper.make_graph(nodes, "nan-policy", [x], [logits, value], [w, v, shape])
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
model.ir_version = 8
onnx.checker.check_model(model)
onnx.save(model, "tests/models/nan-logits.onnx")
