//! Reads the float tensors (initializers and Constant-node values) and the
//! Clip bounds of an ONNX file, so that the native backend takes its weights
//! from the very artifact ONNX Runtime runs: one source of truth, nothing to
//! drift.
//!
//! ONNX is a protobuf (onnx.proto3). Only the few fields needed are decoded:
//! ModelProto.graph (7); GraphProto.node (1), .initializer (5); NodeProto.input
//! (1), .output (2), .op_type (4), .attribute (5); AttributeProto.name (1), .t (5);
//! TensorProto.dims (1), .data_type (2), .float_data (4), .name (8),
//! .raw_data (9), .data_location (14).

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Result};

/// A dense f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub dims: Vec<usize>,
    pub data: Vec<f32>,
}

/// What the native backend reads of an ONNX graph.
#[derive(Debug, Default)]
pub struct OnnxGraph {
    /// All float tensors, by initializer name (or Constant output name).
    pub tensors: HashMap<String, Tensor>,
    /// [min, max] of each Clip node, in graph order.
    pub clips: Vec<[f32; 2]>,
}

pub fn read_graph(path: &Path) -> Result<OnnxGraph> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_onnx(path, &bytes)
}

/// The graph in `bytes`, read from `path` (named in errors).
pub fn parse_onnx(path: &Path, bytes: &[u8]) -> Result<OnnxGraph> {
    parse_model(bytes).map_err(|message| Error::file(path, format!("not a readable ONNX model: {message}")))
}

/// Protobuf wire format reader over a byte slice.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

enum Field<'a> {
    Varint(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
    Fixed64,
}

type Parse<T> = std::result::Result<T, String>;

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Reader { bytes, pos: 0 }
    }

    fn varint(&mut self) -> Parse<u64> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.bytes.get(self.pos).ok_or("truncated varint")?;
            self.pos += 1;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err("varint longer than 10 bytes".into())
    }

    fn take(&mut self, n: usize) -> Parse<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or("truncated field")?;
        let slice = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(slice)
    }

    /// The next (field number, value), or None at the end.
    fn field(&mut self) -> Parse<Option<(u64, Field<'a>)>> {
        if self.pos >= self.bytes.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let value = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => {
                self.take(8)?;
                Field::Fixed64
            }
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| "length overflows")?;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Fixed32(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes"))),
            wire => return Err(format!("unsupported wire type {wire}")),
        };
        Ok(Some((key >> 3, value)))
    }
}

fn parse_model(bytes: &[u8]) -> Parse<OnnxGraph> {
    let mut reader = Reader::new(bytes);
    let mut graph = None;
    while let Some((number, value)) = reader.field()? {
        if let (7, Field::Bytes(bytes)) = (number, value) {
            graph = Some(parse_graph(bytes)?);
        }
    }
    graph.ok_or_else(|| "no graph".into())
}

fn parse_graph(bytes: &[u8]) -> Parse<OnnxGraph> {
    let mut reader = Reader::new(bytes);
    let mut tensors = HashMap::new();
    let mut clip_inputs = Vec::new();
    while let Some((number, value)) = reader.field()? {
        match (number, value) {
            (5, Field::Bytes(t)) => {
                if let Some((name, tensor)) = parse_tensor(t)? {
                    tensors.insert(name, tensor);
                }
            }
            (1, Field::Bytes(node)) => match parse_node(node)? {
                Node::Constant(output, tensor) => {
                    tensors.insert(output, tensor);
                }
                Node::Clip(inputs) => clip_inputs.push(inputs),
                Node::Other => {}
            },
            _ => {}
        }
    }
    // Clip's bounds are its optional inputs 1 and 2 (opset >= 11), named
    // after the nodes that hold them: resolved once every tensor is known.
    // A missing one is no bound on that side.
    let clips = clip_inputs
        .iter()
        .map(|inputs| {
            let bound = |i: usize, none: f32| -> Parse<f32> {
                match inputs.get(i).filter(|n| !n.is_empty()) {
                    None => Ok(none),
                    Some(name) => match tensors.get(name) {
                        Some(t) if t.data.len() == 1 => Ok(t.data[0]),
                        _ => Err(format!("Clip bound '{name}' is not a float scalar")),
                    },
                }
            };
            Ok([bound(1, f32::NEG_INFINITY)?, bound(2, f32::INFINITY)?])
        })
        .collect::<Parse<_>>()?;
    Ok(OnnxGraph { tensors, clips })
}

/// The nodes whose contents the native backend needs.
enum Node {
    /// A Constant node's output name and `value` tensor.
    Constant(String, Tensor),
    /// A Clip node's input names.
    Clip(Vec<String>),
    Other,
}

fn parse_node(bytes: &[u8]) -> Parse<Node> {
    let mut reader = Reader::new(bytes);
    let (mut inputs, mut output, mut op_type, mut value) = (Vec::new(), None, None, None);
    while let Some((number, field)) = reader.field()? {
        match (number, field) {
            (1, Field::Bytes(b)) => inputs.push(utf8(b)?),
            (2, Field::Bytes(b)) if output.is_none() => output = Some(utf8(b)?),
            (4, Field::Bytes(b)) => op_type = Some(utf8(b)?),
            (5, Field::Bytes(attribute)) => {
                let mut a = Reader::new(attribute);
                let (mut name, mut tensor) = (None, None);
                while let Some((n, f)) = a.field()? {
                    match (n, f) {
                        (1, Field::Bytes(b)) => name = Some(utf8(b)?),
                        (5, Field::Bytes(t)) => tensor = parse_tensor(t)?,
                        _ => {}
                    }
                }
                if name.as_deref() == Some("value") {
                    value = tensor;
                }
            }
            _ => {}
        }
    }
    Ok(match (op_type.as_deref(), output, value) {
        (Some("Constant"), Some(output), Some((_, tensor))) => Node::Constant(output, tensor),
        (Some("Clip"), _, _) => Node::Clip(inputs),
        _ => Node::Other,
    })
}

fn utf8(b: &[u8]) -> Parse<String> {
    String::from_utf8(b.to_vec()).map_err(|_| "a name is not UTF-8".to_string())
}

/// TensorProto data type of 32-bit floats.
const FLOAT: u64 = 1;

/// (name, tensor) of a float tensor with its data inline; None for other types.
fn parse_tensor(bytes: &[u8]) -> Parse<Option<(String, Tensor)>> {
    let mut reader = Reader::new(bytes);
    let (mut dims, mut data_type, mut name) = (Vec::new(), 0, String::new());
    let (mut float_data, mut raw) = (Vec::new(), None);
    while let Some((number, value)) = reader.field()? {
        match (number, value) {
            (1, Field::Varint(d)) => dims.push(usize::try_from(d).map_err(|_| "dimension overflows")?),
            (1, Field::Bytes(packed)) => {
                let mut r = Reader::new(packed);
                while r.pos < packed.len() {
                    dims.push(usize::try_from(r.varint()?).map_err(|_| "dimension overflows")?);
                }
            }
            (2, Field::Varint(t)) => data_type = t,
            (4, Field::Fixed32(bits)) => float_data.push(f32::from_bits(bits)),
            (4, Field::Bytes(packed)) => float_data.extend(
                packed
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))),
            ),
            (8, Field::Bytes(b)) => name = utf8(b)?,
            (9, Field::Bytes(b)) => raw = Some(b),
            (14, Field::Varint(1)) => return Err(format!("tensor '{name}' is stored externally")),
            _ => {}
        }
    }
    if data_type != FLOAT {
        return Ok(None);
    }
    let data = match raw {
        Some(raw) => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect(),
        None => float_data,
    };
    let count: usize = dims.iter().product();
    if data.len() != count {
        return Err(format!("tensor '{name}' has {} values for dims {dims:?}", data.len()));
    }
    Ok(Some((name, Tensor { dims, data })))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn varint(mut v: u64, out: &mut Vec<u8>) {
        loop {
            let byte = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                out.push(byte);
                return;
            }
            out.push(byte | 0x80);
        }
    }

    fn bytes_field(number: u64, payload: &[u8], out: &mut Vec<u8>) {
        varint(number << 3 | 2, out);
        varint(payload.len() as u64, out);
        out.extend_from_slice(payload);
    }

    fn tensor(name: &str, dims: &[u64], values: &[f32], raw: bool) -> Vec<u8> {
        let mut t = Vec::new();
        for &d in dims {
            varint(1 << 3, &mut t);
            varint(d, &mut t);
        }
        varint(2 << 3, &mut t);
        varint(FLOAT, &mut t);
        bytes_field(8, name.as_bytes(), &mut t);
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        bytes_field(if raw { 9 } else { 4 }, &data, &mut t);
        t
    }

    fn clip_node(inputs: &[&str]) -> Vec<u8> {
        let mut node = Vec::new();
        for input in inputs {
            bytes_field(1, input.as_bytes(), &mut node);
        }
        bytes_field(2, b"clipped", &mut node);
        bytes_field(4, b"Clip", &mut node);
        node
    }

    fn model(graph: &[u8]) -> Vec<u8> {
        let mut model = Vec::new();
        varint(1 << 3, &mut model); // ir_version
        varint(9, &mut model);
        bytes_field(7, graph, &mut model);
        model
    }

    /// A hand-encoded model: a raw-data initializer, a packed float_data one,
    /// a Constant node and a Clip between a scalar initializer and the
    /// constant, read back exactly; truncation is an error.
    #[test]
    fn reads_initializers_constants_and_clip_bounds() {
        let mut graph = Vec::new();
        bytes_field(
            5,
            &tensor("w", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], true),
            &mut graph,
        );
        bytes_field(5, &tensor("b", &[3], &[-1.0, 0.5, 0.25], false), &mut graph);
        bytes_field(5, &tensor("lo", &[], &[-2.0], true), &mut graph);
        let mut attribute = Vec::new();
        bytes_field(1, b"value", &mut attribute);
        bytes_field(5, &tensor("", &[1], &[7.0], true), &mut attribute);
        let mut node = Vec::new();
        bytes_field(2, b"const_out", &mut node);
        bytes_field(4, b"Constant", &mut node);
        bytes_field(5, &attribute, &mut node);
        bytes_field(1, &node, &mut graph);
        // Before its bound's Constant in graph order would be valid too: bounds resolve at the end.
        bytes_field(1, &clip_node(&["x", "lo", "const_out"]), &mut graph);
        let model = model(&graph);

        let read = parse_model(&model).unwrap();
        assert_eq!(
            read.tensors["w"],
            Tensor {
                dims: vec![2, 3],
                data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
            }
        );
        assert_eq!(read.tensors["b"].data, vec![-1.0, 0.5, 0.25]);
        assert_eq!(read.tensors["const_out"].data, vec![7.0]);
        assert_eq!(read.clips, vec![[-2.0, 7.0]]);
        assert!(parse_model(&model[..model.len() - 3]).is_err());
        assert!(parse_model(b"\x08\x09").is_err(), "no graph");
    }

    fn clip_graph(inputs: &[&str]) -> Vec<u8> {
        let mut graph = Vec::new();
        bytes_field(5, &tensor("lo", &[], &[-2.0], true), &mut graph);
        bytes_field(5, &tensor("w", &[2], &[1.0, 2.0], true), &mut graph);
        bytes_field(1, &clip_node(inputs), &mut graph);
        model(&graph)
    }

    /// A Clip whose bound is a vector or names no tensor cannot be read as a bound.
    #[test]
    fn clip_bounds_must_be_scalars() {
        for inputs in [&["x", "lo", "w"][..], &["x", "nowhere", "lo"]] {
            let err = parse_model(&clip_graph(inputs)).unwrap_err();
            assert!(err.contains("Clip"), "{inputs:?}: {err}");
        }
    }

    /// A bound left out (absent, or an empty name) clips nothing on its side, as in ONNX.
    #[test]
    fn a_missing_clip_bound_is_unbounded() {
        let read = |inputs: &[&str]| parse_model(&clip_graph(inputs)).unwrap().clips;
        assert_eq!(read(&["x", "lo"]), vec![[-2.0, f32::INFINITY]]);
        assert_eq!(read(&["x", "", "lo"]), vec![[f32::NEG_INFINITY, -2.0]]);
        assert_eq!(read(&["x"]), vec![[f32::NEG_INFINITY, f32::INFINITY]]);
    }
}
