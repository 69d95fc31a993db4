//! The Open Inference Protocol's (KServe v2) wire types: input tensors read straight into flat
//! `f32` rows, inference requests and responses, and model metadata.
//!
//! Tensors are parsed here, before any model is touched, so every malformed input is a 4xx
//! with a message naming the tensor at fault.

use serde::de::{self, DeserializeSeed, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use super::MAX_BATCH;
use crate::ApiError;

/// `v` as an `f32`, or an error for a value that is not finite once narrowed.
pub(crate) fn checked_f32<E: de::Error>(v: f64) -> Result<f32, E> {
    let f = v as f32;
    if f.is_finite() {
        Ok(f)
    } else {
        Err(E::custom(format!("{v} is not a finite f32")))
    }
}

/// Tensor data: numbers (or booleans, as 0/1), flat in row-major order or nested to any
/// depth, read straight from the body into one `Vec<f32>` with no intermediate JSON tree.
#[derive(Default)]
pub(crate) struct TensorData(pub(super) Vec<f32>);

struct Flatten<'a>(&'a mut Vec<f32>);

impl<'de> DeserializeSeed<'de> for Flatten<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Flatten<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a number, a boolean or a list of them")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<(), E> {
        self.0.push(checked_f32(v)?);
        Ok(())
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<(), E> {
        self.visit_f64(v as f64)
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<(), E> {
        self.visit_f64(v as f64)
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<(), E> {
        self.0.push(if v { 1.0 } else { 0.0 });
        Ok(())
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element_seed(Flatten(&mut *self.0))?.is_some() {}
        Ok(())
    }
}

impl<'de> Deserialize<'de> for TensorData {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut out = Vec::new();
        Flatten(&mut out).deserialize(d)?;
        Ok(TensorData(out))
    }
}

/// A batch of transitions from named inputs.
pub(super) struct Batch {
    pub(super) obs: Vec<f32>,
    pub(super) act: Vec<f32>,
    pub(super) next: Vec<f32>,
    pub(super) done: Vec<f32>,
}

/// An input tensor (Open Inference Protocol).
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct Tensor {
    /// `obs`, `action`, `next_obs` or `done` (optional, zeros when left out).
    #[schema(example = "obs")]
    pub(super) name: String,
    /// `[B, D]` (or `[B]`, for `done` and one-column inputs).
    #[schema(example = json!([1, 12]))]
    shape: Vec<i64>,
    /// A numeric type: `FP32` (any of `FP64`, `FP16`, `INT32`, `INT64`, `BOOL` reads the same).
    #[schema(example = "FP32")]
    pub(super) datatype: String,
    /// Row-major values, flat or nested; left out when `parameters.binary_data_size` says the
    /// values follow the JSON as raw bytes (the binary tensor data extension).
    #[serde(default)]
    #[schema(value_type = Option<Vec<f32>>)]
    pub(super) data: Option<TensorData>,
    /// `binary_data_size`: bytes of this tensor in the binary part of the body.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub(super) parameters: Option<Value>,
}

/// Check named input tensors against a model's dims (`od`, `ad`) and gather them into a batch.
pub(super) fn batch_from_tensors(
    inputs: Vec<Tensor>,
    od: usize,
    ad: usize,
) -> Result<Batch, ApiError> {
    let mut got: [Option<Vec<f32>>; 4] = Default::default();
    let mut rows: Option<usize> = None;
    for t in inputs {
        let (slot, want_cols) = match t.name.as_str() {
            "obs" => (0, od),
            "action" => (1, ad),
            "next_obs" => (2, od),
            "done" => (3, 1),
            other => {
                return Err(ApiError::BadRequest(format!(
                    "unknown input `{other}` (obs, action, next_obs, done)"
                )));
            }
        };
        if !matches!(
            t.datatype.as_str(),
            "FP32" | "FP64" | "FP16" | "INT32" | "INT64" | "BOOL"
        ) {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: datatype {} is not numeric",
                t.name, t.datatype
            )));
        }
        if t.shape.iter().any(|&d| d < 0) || t.shape.is_empty() || t.shape.len() > 2 {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: shape {:?} must be [B] or [B, D] with D ≥ 0",
                t.name, t.shape
            )));
        }
        let b = t.shape[0] as usize;
        let cols = if t.shape.len() == 2 {
            t.shape[1] as usize
        } else {
            1
        };
        if cols != want_cols {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: shape {:?}, expected [B, {want_cols}]",
                t.name, t.shape
            )));
        }
        if b > MAX_BATCH {
            return Err(ApiError::TooMany(format!(
                "batch of {b} rows is over the limit of {MAX_BATCH}"
            )));
        }
        if *rows.get_or_insert(b) != b {
            return Err(ApiError::BadRequest(
                "inputs disagree on the batch size".into(),
            ));
        }
        let data = t
            .data
            .ok_or_else(|| ApiError::BadRequest(format!("input `{}` has no `data`", t.name)))?
            .0;
        if Some(data.len()) != b.checked_mul(cols) {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: {} values for shape {:?}",
                t.name,
                data.len(),
                t.shape
            )));
        }
        if got[slot].replace(data).is_some() {
            return Err(ApiError::BadRequest(format!(
                "input `{}` given twice",
                t.name
            )));
        }
    }
    let n = rows.ok_or_else(|| ApiError::BadRequest("no inputs".into()))?;
    let [obs, act, next, done] = got;
    let need = |x: Option<Vec<f32>>, k: &str| {
        x.ok_or_else(|| ApiError::BadRequest(format!("missing input `{k}`")))
    };
    Ok(Batch {
        obs: need(obs, "obs")?,
        act: need(act, "action")?,
        next: need(next, "next_obs")?,
        done: done.unwrap_or_else(|| vec![0.0; n]),
    })
}

/// An output asked for by name.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct RequestedOutput {
    /// `reward`, `discriminator`, `proximity` or `proximity_next`.
    #[schema(example = "reward")]
    pub(super) name: String,
    /// `binary_data`: return this output as raw bytes after the JSON (the binary tensor data
    /// extension), overriding the request's `binary_data_output`.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub(super) parameters: Option<Value>,
}

/// Score transitions (Open Inference Protocol inference request).
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct InferRequest {
    /// Echoed in the response.
    #[serde(default)]
    pub(super) id: Option<String>,
    /// `obs`, `action`, `next_obs` and (optionally) `done`.
    pub(super) inputs: Vec<Tensor>,
    /// The outputs to return; all four when left out.
    #[serde(default)]
    pub(super) outputs: Option<Vec<RequestedOutput>>,
    /// `binary_data_output`: return every output as raw bytes after the JSON.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub(super) parameters: Option<Value>,
}

/// An output tensor: one value per transition.
#[derive(Serialize, ToSchema)]
pub(crate) struct OutputTensor {
    #[schema(example = "reward")]
    pub(super) name: &'static str,
    /// `[B]`.
    pub(super) shape: [usize; 1],
    #[schema(example = "FP32")]
    pub(super) datatype: &'static str,
    /// The values; left out when they follow the JSON as raw bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) data: Option<Vec<f32>>,
    /// `binary_data_size`, for an output returned as raw bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub(super) parameters: Option<Value>,
}

/// Scores (Open Inference Protocol inference response).
#[derive(Serialize, ToSchema)]
pub(crate) struct InferResponse {
    pub(super) model_name: String,
    #[schema(example = "1")]
    pub(super) model_version: &'static str,
    /// The request's `id`, when it had one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) id: Option<String>,
    pub(super) outputs: Vec<OutputTensor>,
}

/// The outputs a model gives, by name.
pub(super) const OUTPUTS: [&str; 4] = ["reward", "discriminator", "proximity", "proximity_next"];

/// The four outputs, in [`OUTPUTS`] order.
pub(super) type Cols = [Vec<f32>; 4];

/// A tensor a model takes or gives (Open Inference Protocol metadata).
#[derive(Serialize, ToSchema)]
pub(crate) struct TensorMetadata {
    pub(super) name: &'static str,
    pub(super) datatype: &'static str,
    /// `-1` is the batch dimension.
    pub(super) shape: Vec<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub(super) parameters: Option<Value>,
}

/// Model metadata (Open Inference Protocol).
#[derive(Serialize, ToSchema)]
pub(crate) struct ModelMetadata {
    pub(super) name: String,
    pub(super) versions: Vec<&'static str>,
    #[schema(example = "mpg")]
    pub(super) platform: &'static str,
    pub(super) inputs: Vec<TensorMetadata>,
    pub(super) outputs: Vec<TensorMetadata>,
}

/// A model's readiness.
#[derive(Serialize, ToSchema)]
pub(crate) struct ModelReady {
    pub(super) name: String,
    pub(super) ready: bool,
}
