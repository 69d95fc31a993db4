//! Safetensors files of flat `f32` buffers: the saved policy and the trainer checkpoint.
//!
//! The buffers that train and act are written as they are (little-endian `f32` with their
//! shapes), and read back into the same buffers, so no tensor library stands between the
//! weights and their file.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Result, TrainError};

/// One tensor to write: its name, shape and values (row-major).
pub(crate) type Named<'a> = (String, Vec<usize>, &'a [f32]);

/// The tensors of a safetensors file, by name: shape and values.
#[derive(Debug, Default)]
pub(crate) struct Tensors(HashMap<String, (Vec<usize>, Vec<f32>)>);

impl Tensors {
    /// The shape and values of `name`, if the file has it.
    pub(crate) fn raw(&self, name: &str) -> Option<&(Vec<usize>, Vec<f32>)> {
        self.0.get(name)
    }

    /// The values of `name`, which must be in the file with `shape`.
    pub(crate) fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32]> {
        let (dims, data) = self
            .raw(name)
            .ok_or_else(|| TrainError::InvalidInput(format!("checkpoint lacks `{name}`")))?;
        if dims.as_slice() != shape {
            return Err(TrainError::InvalidInput(format!(
                "`{name}` has shape {dims:?} in the checkpoint, {shape:?} here"
            )));
        }
        Ok(data)
    }
}

/// The tensors of a safetensors file (as written by [`safetensors_bytes`]); a missing or
/// malformed file is an error naming it.
pub(crate) fn read_safetensors(path: &Path) -> Result<Tensors> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| TrainError::format(path, e.to_string()))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(TrainError::format(
                path,
                format!("`{name}` is {:?}, not F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        out.insert(name, (view.shape().to_vec(), data));
    }
    Ok(Tensors(out))
}

/// The safetensors file of `named` f32 tensors.
pub(crate) fn safetensors_bytes(named: &[Named<'_>]) -> Result<Vec<u8>> {
    let bytes: Vec<Vec<u8>> = named
        .iter()
        .map(|(_, _, data)| data.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let tensors: Vec<(String, safetensors::tensor::TensorView<'_>)> = named
        .iter()
        .zip(&bytes)
        .map(|((n, shape, _), bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.clone(), v))
                .map_err(|e| TrainError::InvalidInput(format!("safetensors: {e}")))
        })
        .collect::<Result<_>>()?;
    safetensors::serialize(tensors, None)
        .map_err(|e| TrainError::InvalidInput(format!("safetensors: {e}")))
}
