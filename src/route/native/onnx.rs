//! Recognising the Table 1 network in an ONNX file, node by node as `dmfb train` exports it:
//! `Conv, Relu, Conv, Relu, MaxPool` three times, `Reshape`, then for each of the two outputs
//! (logits, value) `MatMul, Reshape (the bias), Add`. Every attribute that changes the
//! arithmetic is checked; any difference leaves the file to tract.

use super::conv::{Conv3x3, pooled};
use super::{Head, NativeNet, lanes};
use crate::rl::encode::ObsShape;
use std::collections::HashMap;
use tract_onnx::pb::{GraphProto, ModelProto, NodeProto, TensorProto};

/// Why a file is not run natively (it then runs through tract, which is always correct).
type Refusal = String;

/// The network in the decoded ONNX file `proto` for observations of `shape`, or why it is not
/// the Table 1 network.
pub fn recognise(proto: &ModelProto, shape: ObsShape) -> Result<NativeNet, Refusal> {
    recognise_for(proto, shape, lanes())
}

/// [`recognise`] with the weights packed for SIMD vectors of `lanes` floats.
pub(super) fn recognise_for(proto: &ModelProto, shape: ObsShape, lanes: usize) -> Result<NativeNet, Refusal> {
    let graph = proto.graph.as_ref().ok_or("no graph")?;
    let weights: HashMap<&str, &TensorProto> = graph.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
    let nodes = &graph.node;
    if nodes.len() != 15 + 1 + 6 {
        return Err(format!("{} nodes, not the Table 1 network's 22", nodes.len()));
    }
    let (mut h, mut w, mut channels) = (shape.height, shape.width, shape.channels);
    let mut flowing = graph.input.first().ok_or("no input")?.name.clone();
    let mut convs = Vec::new();
    for block in nodes[..15].chunks_exact(5) {
        for (i, pair) in block[..4].chunks_exact(2).enumerate() {
            let (conv, relu) = (&pair[0], &pair[1]);
            expect(conv, "Conv", &flowing)?;
            check_conv(conv)?;
            expect(relu, "Relu", output(conv)?)?;
            let weight = floats(&weights, conv.input.get(1), &[0, channels as i64, 3, 3])?;
            let bias = floats(&weights, conv.input.get(2), &[0])?;
            let layer = Conv3x3::new(&weight, &bias, channels, h, w, lanes, i == 1)
                .ok_or_else(|| format!("{}: channels do not fit the SIMD panels", conv.name))?;
            channels = layer.cout();
            convs.push(layer);
            flowing = output(relu)?.to_string();
        }
        let pool = &block[4];
        expect(pool, "MaxPool", &flowing)?;
        check_pool(pool)?;
        (h, w) = (pooled(h), pooled(w));
        flowing = output(pool)?.to_string();
    }
    let reshape = &nodes[15];
    expect(reshape, "Reshape", &flowing)?;
    let flat = output(reshape)?;
    let mut heads = nodes[16..]
        .chunks_exact(3)
        .map(|head| read_head(head, flat, &weights, (channels, h, w)));
    let logits = heads.next().ok_or("no logits head")??;
    let value = heads.next().ok_or("no value head")??;
    let outputs: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
    let heads_out = [output(&nodes[18])?, output(&nodes[21])?];
    if outputs != heads_out || value.bias.len() != 1 {
        return Err("the heads are not the graph's outputs (logits, value)".into());
    }
    check_io(graph)?;
    Ok(NativeNet {
        shape,
        convs,
        logits,
        value,
    })
}

fn output(node: &NodeProto) -> Result<&str, Refusal> {
    match node.output.as_slice() {
        [one] => Ok(one),
        _ => Err(format!("{} has {} outputs", node.name, node.output.len())),
    }
}

fn expect(node: &NodeProto, op: &str, input: &str) -> Result<(), Refusal> {
    if node.op_type != op || node.input.first().map(String::as_str) != Some(input) || !node.domain.is_empty() {
        return Err(format!(
            "{} is {} on {:?}, not {op} on {input}",
            node.name, node.op_type, node.input
        ));
    }
    Ok(())
}

/// The node's integer-list attribute `name`, or `default` when absent.
fn ints<'a>(node: &'a NodeProto, name: &str, default: &'a [i64]) -> &'a [i64] {
    node.attribute
        .iter()
        .find(|a| a.name == name)
        .map(|a| a.ints.as_slice())
        .unwrap_or(default)
}

fn only_attributes(node: &NodeProto, known: &[&str]) -> Result<(), Refusal> {
    match node.attribute.iter().find(|a| !known.contains(&a.name.as_str())) {
        Some(a) => Err(format!("{} has attribute {}", node.name, a.name)),
        None => Ok(()),
    }
}

fn check_conv(node: &NodeProto) -> Result<(), Refusal> {
    only_attributes(node, &["strides", "dilations", "pads", "group", "kernel_shape"])?;
    let group = node.attribute.iter().find(|a| a.name == "group").map_or(1, |a| a.i);
    let same = ints(node, "strides", &[1, 1]) == [1, 1]
        && ints(node, "dilations", &[1, 1]) == [1, 1]
        && ints(node, "pads", &[]) == [1, 1, 1, 1]
        && ints(node, "kernel_shape", &[3, 3]) == [3, 3]
        && group == 1
        && node.input.len() == 3;
    if !same {
        return Err(format!("{} is not a biased 3×3 same convolution", node.name));
    }
    Ok(())
}

fn check_pool(node: &NodeProto) -> Result<(), Refusal> {
    only_attributes(node, &["kernel_shape", "strides", "dilations", "pads", "ceil_mode"])?;
    let ceil = node.attribute.iter().find(|a| a.name == "ceil_mode").map_or(0, |a| a.i);
    let same = ints(node, "kernel_shape", &[]) == [2, 2]
        && ints(node, "strides", &[1, 1]) == [2, 2]
        && ints(node, "dilations", &[1, 1]) == [1, 1]
        && ints(node, "pads", &[0, 0, 0, 0]) == [0, 0, 0, 0]
        && ceil == 1;
    if !same {
        return Err(format!("{} is not the 2×2 ceil-mode pool", node.name));
    }
    Ok(())
}

/// `MatMul(flat, W)`, `Reshape(bias)`, `Add`: the head with its weight rows moved from the
/// channels-first flattening to the channels-last one the native maps have.
fn read_head(
    nodes: &[NodeProto],
    flat: &str,
    weights: &HashMap<&str, &TensorProto>,
    (c, h, w): (usize, usize, usize),
) -> Result<Head, Refusal> {
    let [matmul, reshape, add] = nodes else {
        return Err("a head is not three nodes".into());
    };
    expect(matmul, "MatMul", flat)?;
    let flat_len = c * h * w;
    let weight = floats(weights, matmul.input.get(1), &[flat_len as i64, 0])?;
    let outputs = weight.len() / flat_len;
    if outputs == 0 {
        return Err("a head has no outputs".into());
    }
    let bias_name = reshape.input.first().ok_or("a head's bias is missing")?;
    if reshape.op_type != "Reshape" || add.op_type != "Add" {
        return Err("a head is not MatMul, Reshape, Add".into());
    }
    if add.input.as_slice() != [output(matmul)?, output(reshape)?] {
        return Err("a head's Add does not add its bias".into());
    }
    let bias = floats(weights, Some(bias_name), &[outputs as i64])?;
    let mut moved = vec![0.0; weight.len()];
    for ch in 0..c {
        for pos in 0..h * w {
            for o in 0..outputs {
                moved[o * flat_len + pos * c + ch] = weight[(ch * h * w + pos) * outputs + o];
            }
        }
    }
    Ok(Head { weight: moved, bias })
}

/// The float initializer `name` with dimensions `dims` (0: any), as a flat vector.
fn floats(weights: &HashMap<&str, &TensorProto>, name: Option<&String>, dims: &[i64]) -> Result<Vec<f32>, Refusal> {
    let name = name.ok_or("an input is missing")?;
    let proto = weights
        .get(name.as_str())
        .ok_or_else(|| format!("{name} is not a constant"))?;
    let fits = proto.dims.len() == dims.len() && proto.dims.iter().zip(dims).all(|(d, want)| *want == 0 || d == want);
    if !fits {
        return Err(format!("{name} is {:?}, not {dims:?}", proto.dims));
    }
    let tensor = tract_onnx::tensor::load_tensor(&tract_onnx::data_resolver::FopenDataResolver, proto, None)
        .map_err(|e| format!("{name}: {e}"))?;
    let values = tensor
        .to_plain_array_view::<f32>()
        .map_err(|e| format!("{name}: {e}"))?;
    Ok(values.iter().copied().collect())
}

/// The graph has one input (besides its constants) and two outputs.
fn check_io(graph: &GraphProto) -> Result<(), Refusal> {
    let inputs = graph
        .input
        .iter()
        .filter(|i| !graph.initializer.iter().any(|t| t.name == i.name))
        .count();
    if inputs != 1 || graph.output.len() != 2 {
        return Err(format!("{inputs} inputs and {} outputs", graph.output.len()));
    }
    Ok(())
}
