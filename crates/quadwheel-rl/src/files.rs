//! Safetensors helpers shared by checkpoints and policy files; atomic writes.

use crate::RlError;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// An owned tensor to serialise.
pub(crate) struct OwnedTensor {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl OwnedTensor {
    pub fn f32(name: &str, shape: Vec<usize>, data: &[f32]) -> Self {
        Self {
            name: name.to_string(),
            dtype: Dtype::F32,
            shape,
            bytes: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
    pub fn f64(name: &str, data: &[f64]) -> Self {
        Self {
            name: name.to_string(),
            dtype: Dtype::F64,
            shape: vec![data.len()],
            bytes: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
    pub fn u8(name: &str, data: &[u8]) -> Self {
        Self {
            name: name.to_string(),
            dtype: Dtype::U8,
            shape: vec![data.len()],
            bytes: data.to_vec(),
        }
    }
}

/// Serialise tensors + metadata and write them atomically (temp file in the same folder, then rename).
pub(crate) fn write_safetensors(
    path: &Path,
    tensors: &[OwnedTensor],
    metadata: HashMap<String, String>,
) -> Result<(), RlError> {
    let bad = |msg: String| RlError::BadFile {
        path: path.display().to_string(),
        msg,
    };
    let mut views = Vec::with_capacity(tensors.len());
    for t in tensors {
        let v = TensorView::new(t.dtype, t.shape.clone(), &t.bytes)
            .map_err(|e| bad(format!("tensor {}: {e}", t.name)))?;
        views.push((t.name.clone(), v));
    }
    let bytes = safetensors::serialize(views, &Some(metadata)).map_err(|e| bad(e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` atomically ([`quadwheel_robot::fsutil::write_atomic`]), making its
/// folder first.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RlError> {
    let io = |e| RlError::Io(path.display().to_string(), e);
    quadwheel_robot::fsutil::create_parent_dir(path).map_err(io)?;
    quadwheel_robot::fsutil::write_atomic(path, bytes).map_err(io)
}

/// A parsed safetensors file: bytes kept alive by the caller.
pub(crate) struct Reader<'a> {
    pub path: String,
    pub st: SafeTensors<'a>,
    pub meta: HashMap<String, String>,
}

impl<'a> Reader<'a> {
    pub fn new(path: &Path, bytes: &'a [u8]) -> Result<Self, RlError> {
        let p = path.display().to_string();
        let st = SafeTensors::deserialize(bytes).map_err(|e| RlError::BadFile {
            path: p.clone(),
            msg: format!("truncated or not a safetensors file ({e:?})"),
        })?;
        let (_, md) = SafeTensors::read_metadata(bytes).map_err(|e| RlError::BadFile {
            path: p.clone(),
            msg: format!("unreadable header ({e:?})"),
        })?;
        let meta = md.metadata().clone().unwrap_or_default();
        Ok(Self { path: p, st, meta })
    }

    pub fn err(&self, msg: String) -> RlError {
        RlError::BadFile {
            path: self.path.clone(),
            msg,
        }
    }

    pub fn meta(&self, key: &str) -> Result<&str, RlError> {
        self.meta
            .get(key)
            .map(|s| s.as_str())
            .ok_or_else(|| self.err(format!("metadata key '{key}' missing")))
    }

    pub fn meta_json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, RlError> {
        serde_json::from_str(self.meta(key)?)
            .map_err(|e| self.err(format!("metadata '{key}': {e}")))
    }

    pub fn has(&self, name: &str) -> bool {
        self.st.tensor(name).is_ok()
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&'a [u8], RlError> {
        let t = self
            .st
            .tensor(name)
            .map_err(|_| self.err(format!("tensor '{name}' missing")))?;
        if t.dtype() != dtype {
            return Err(self.err(format!(
                "tensor '{name}': dtype {:?}, expected {dtype:?}",
                t.dtype()
            )));
        }
        if t.shape() != shape {
            return Err(self.err(format!(
                "tensor '{name}': shape {:?}, expected {shape:?} (a different network shape?)",
                t.shape()
            )));
        }
        Ok(t.data())
    }

    /// An f32 tensor of this shape; refused unless every value is finite (every f32 tensor of a
    /// policy or checkpoint is weights, optimiser moments or normaliser statistics).
    pub fn f32(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, RlError> {
        let d = self.raw(name, Dtype::F32, shape)?;
        let v: Vec<f32> = d
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        self.finite(name, v.iter().map(|&x| f64::from(x)))?;
        Ok(v)
    }

    /// An f64 tensor of this length; refused unless every value is finite.
    pub fn f64(&self, name: &str, len: usize) -> Result<Vec<f64>, RlError> {
        let d = self.raw(name, Dtype::F64, &[len])?;
        let v: Vec<f64> = d
            .chunks_exact(8)
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                f64::from_le_bytes(b)
            })
            .collect();
        self.finite(name, v.iter().copied())?;
        Ok(v)
    }

    /// The first non-finite value of tensor `name`, as an error naming the tensor, index and value.
    fn finite(&self, name: &str, values: impl Iterator<Item = f64>) -> Result<(), RlError> {
        match values.enumerate().find(|(_, x)| !x.is_finite()) {
            Some((i, x)) => Err(self.err(format!(
                "tensor '{name}': value [{i}] is {x} (weights and statistics must be finite)"
            ))),
            None => Ok(()),
        }
    }

    pub fn u8(&self, name: &str) -> Result<Vec<u8>, RlError> {
        let t = self
            .st
            .tensor(name)
            .map_err(|_| self.err(format!("tensor '{name}' missing")))?;
        Ok(t.data().to_vec())
    }
}
