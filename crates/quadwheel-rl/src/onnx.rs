//! ONNX export of a policy's actor, for running it on a robot (onnxruntime, TensorRT, ...), as
//! rsl_rl's `export_policy_as_onnx` does: input `obs` `[batch, obs_dim]` float32, output `actions`
//! `[batch, action_dim]`, the deterministic mean action (the observation normaliser folded in when
//! the policy has one). What turns actions into joint targets (scales, clip, default pose) is the
//! task's and travels as metadata (`layout`, `task`, plus what the caller adds).
//!
//! The messages below are the subset of `onnx.proto` (ONNX IR 8) such a graph needs, with the
//! field numbers of the spec, encoded by `prost`.

use crate::mlp::{Activation, MlpSpec};
use crate::RlError;
use prost::Message;
use std::path::Path;

/// ONNX IR version written (ONNX 1.10+ reads it).
pub const IR_VERSION: i64 = 8;
/// Default-domain opset: Gemm, Elu, Relu, Tanh, Sub and Mul as of opset 13.
pub const OPSET: i64 = 13;

#[derive(Clone, PartialEq, Message)]
pub struct ModelProto {
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    #[prost(string, tag = "2")]
    pub producer_name: String,
    #[prost(string, tag = "3")]
    pub producer_version: String,
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    pub domain: String,
    #[prost(int64, tag = "2")]
    pub version: i64,
}

#[derive(Clone, PartialEq, Message)]
pub struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    pub key: String,
    #[prost(string, tag = "2")]
    pub value: String,
}

#[derive(Clone, PartialEq, Message)]
pub struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    pub name: String,
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    #[prost(string, tag = "3")]
    pub name: String,
    #[prost(string, tag = "4")]
    pub op_type: String,
}

/// `TensorProto.DataType.FLOAT`.
pub const FLOAT: i32 = 1;

#[derive(Clone, PartialEq, Message)]
pub struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    #[prost(string, tag = "8")]
    pub name: String,
    /// Little-endian float32 values, row-major.
    #[prost(bytes = "vec", tag = "9")]
    pub raw_data: Vec<u8>,
}

#[derive(Clone, PartialEq, Message)]
pub struct ValueInfoProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TypeProto {
    #[prost(message, optional, tag = "1")]
    pub tensor_type: Option<TensorTypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    pub elem_type: i32,
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

#[derive(Clone, PartialEq, Message)]
pub struct Dimension {
    #[prost(int64, optional, tag = "1")]
    pub dim_value: Option<i64>,
    #[prost(string, optional, tag = "2")]
    pub dim_param: Option<String>,
}

fn tensor(name: &str, dims: &[usize], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: FLOAT,
        name: name.into(),
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// A float32 `[batch, width]` graph input or output.
fn batch_value(name: &str, width: usize) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        Dimension {
                            dim_value: None,
                            dim_param: Some("batch".into()),
                        },
                        Dimension {
                            dim_value: Some(width as i64),
                            dim_param: None,
                        },
                    ],
                }),
            }),
        }),
    }
}

fn node(op: &str, name: &str, input: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: input.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: name.into(),
        op_type: op.into(),
    }
}

/// The ONNX model of an MLP actor: `params` in [`MlpSpec`]'s layout (per layer a row-major
/// `[in, out]` weight, then the bias), `obs_norm` an optional `(mean, inv_std)` applied first
/// (`(obs - mean) * inv_std`), `metadata` key/value strings.
pub fn actor_model(
    spec: &MlpSpec,
    params: &[f32],
    obs_norm: Option<(&[f32], &[f32])>,
    metadata: &[(String, String)],
) -> Result<ModelProto, RlError> {
    if params.len() != spec.num_params() {
        return Err(RlError::Config(format!(
            "onnx export: {} parameters for a network of {}",
            params.len(),
            spec.num_params()
        )));
    }
    let (obs_dim, n_layers) = (spec.sizes[0], spec.num_layers());
    let mut nodes = Vec::new();
    let mut inits = Vec::new();
    let mut x = "obs".to_string();
    if let Some((mean, inv)) = obs_norm {
        if mean.len() != obs_dim || inv.len() != obs_dim {
            return Err(RlError::Config(format!(
                "onnx export: normaliser of width {} / {} for {obs_dim} observations",
                mean.len(),
                inv.len()
            )));
        }
        inits.push(tensor("obs_norm.mean", &[obs_dim], mean));
        inits.push(tensor("obs_norm.inv_std", &[obs_dim], inv));
        nodes.push(node(
            "Sub",
            "obs_norm.sub",
            &["obs", "obs_norm.mean"],
            "obs_centred",
        ));
        nodes.push(node(
            "Mul",
            "obs_norm.mul",
            &["obs_centred", "obs_norm.inv_std"],
            "obs_normalised",
        ));
        x = "obs_normalised".into();
    }
    let act_op = match spec.activation {
        Activation::Elu => "Elu",
        Activation::Relu => "Relu",
        Activation::Tanh => "Tanh",
    };
    for l in 0..n_layers {
        let (wo, bo) = spec.layer_offsets(l);
        let (fi, fo) = (spec.sizes[l], spec.sizes[l + 1]);
        let (w, b) = (format!("actor.{l}.weight"), format!("actor.{l}.bias"));
        inits.push(tensor(&w, &[fi, fo], &params[wo..bo]));
        inits.push(tensor(&b, &[fo], &params[bo..bo + fo]));
        let last = l + 1 == n_layers;
        let z = if last {
            "actions".to_string()
        } else {
            format!("actor.{l}.linear")
        };
        // Gemm: z = x W + b (transB = 0: W is [in, out] as stored).
        nodes.push(node("Gemm", &format!("actor.{l}.gemm"), &[&x, &w, &b], &z));
        x = z;
        if !last {
            let a = format!("actor.{l}.out");
            nodes.push(node(act_op, &format!("actor.{l}.act"), &[&x], &a));
            x = a;
        }
    }
    Ok(ModelProto {
        ir_version: IR_VERSION,
        producer_name: "quadwheel".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(GraphProto {
            node: nodes,
            name: "actor".into(),
            initializer: inits,
            input: vec![batch_value("obs", obs_dim)],
            output: vec![batch_value("actions", spec.sizes[n_layers])],
        }),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        metadata_props: metadata
            .iter()
            .map(|(k, v)| StringStringEntryProto {
                key: k.clone(),
                value: v.clone(),
            })
            .collect(),
    })
}

/// Writes `model` to `path` atomically.
pub fn write_model(path: &Path, model: &ModelProto) -> Result<(), RlError> {
    crate::files::write_atomic(path, &model.encode_to_vec())
}
