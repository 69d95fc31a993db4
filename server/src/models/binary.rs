//! The binary tensor data extension of the Open Inference Protocol (as Triton defines it, and
//! as NVIDIA's `tritonclient` uses by default): a request body is a JSON header of
//! `Inference-Header-Content-Length` bytes followed by the raw bytes of every input whose
//! `parameters.binary_data_size` is set, in input order; a response carries outputs the same
//! way when the request asks (`parameters.binary_data_output`, or an output's own
//! `parameters.binary_data`).
//!
//! Raw tensors are little-endian, row-major, of the tensor's `datatype`; `BOOL` is one byte.

use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::kserve::{InferResponse, Tensor, TensorData};
use crate::ApiError;

/// The header that frames a request or response: the length of its JSON part.
pub(super) const HEADER: &str = "inference-header-content-length";

/// Split `body` into its JSON header and its binary part, as `headers` frame it (all JSON
/// when they do not).
pub fn split_body<'a>(
    headers: &HeaderMap,
    body: &'a [u8],
) -> Result<(&'a [u8], &'a [u8]), ApiError> {
    let Some(v) = headers.get(HEADER) else {
        return Ok((body, &[]));
    };
    let n: usize = v
        .to_str()
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .ok_or_else(|| ApiError::BadRequest(format!("{HEADER} must be a byte count, got {v:?}")))?;
    if n > body.len() {
        return Err(ApiError::BadRequest(format!(
            "{HEADER} is {n}, but the body has {} bytes",
            body.len()
        )));
    }
    Ok(body.split_at(n))
}

/// Bytes per element of a datatype's raw form.
fn width(datatype: &str) -> Option<usize> {
    Some(match datatype {
        "BOOL" | "INT8" | "UINT8" => 1,
        "FP16" | "INT16" | "UINT16" => 2,
        "FP32" | "INT32" | "UINT32" => 4,
        "FP64" | "INT64" | "UINT64" => 8,
        _ => return None,
    })
}

/// An IEEE half as an `f32` (exact: every half is an `f32`).
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f32::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f32.powi(-24),
        31 if frac == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        e => sign * (1.0 + frac / 1024.0) * 2f32.powi(e - 15),
    }
}

/// Decode `raw` (little-endian elements of `datatype`) into `f32`s; `what` names the tensor.
fn decode(raw: &[u8], datatype: &str, what: &str) -> Result<Vec<f32>, ApiError> {
    let w = width(datatype).ok_or_else(|| {
        ApiError::BadRequest(format!(
            "input `{what}`: datatype {datatype} is not numeric"
        ))
    })?;
    if !raw.len().is_multiple_of(w) {
        return Err(ApiError::BadRequest(format!(
            "input `{what}`: {} bytes are not whole {datatype} values",
            raw.len()
        )));
    }
    let out: Vec<f32> = raw
        .chunks_exact(w)
        .map(|c| match (datatype, w) {
            ("FP16", _) => f16_to_f32(u16::from_le_bytes([c[0], c[1]])),
            ("FP32", _) => f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
            ("FP64", _) => f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32,
            ("INT16", _) => f32::from(i16::from_le_bytes([c[0], c[1]])),
            ("UINT16", _) => f32::from(u16::from_le_bytes([c[0], c[1]])),
            ("INT32", _) => i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32,
            ("UINT32", _) => u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32,
            ("INT64", _) => i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32,
            ("UINT64", _) => u64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32,
            ("INT8", _) => f32::from(c[0] as i8),
            _ => f32::from(c[0]),
        })
        .collect();
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        return Err(ApiError::BadRequest(format!(
            "input `{what}`[{i}] is {} (inputs must be finite)",
            out[i]
        )));
    }
    Ok(out)
}

/// Give every input that names a `binary_data_size` its data from `binary`, in order; the
/// binary part must be used up exactly, and an input has `data` or binary data, not both.
pub(super) fn attach(inputs: &mut [Tensor], binary: &[u8]) -> Result<(), ApiError> {
    let mut at = 0usize;
    for t in inputs.iter_mut() {
        let size = t
            .parameters
            .as_ref()
            .and_then(|p| p.get("binary_data_size"));
        let Some(size) = size else {
            if t.data.is_none() {
                return Err(ApiError::BadRequest(format!(
                    "input `{}` has neither `data` nor a `binary_data_size`",
                    t.name
                )));
            }
            continue;
        };
        let n = size
            .as_u64()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| {
                ApiError::BadRequest(format!(
                    "input `{}`: binary_data_size must be a byte count, got {size}",
                    t.name
                ))
            })?;
        if t.data.is_some() {
            return Err(ApiError::BadRequest(format!(
                "input `{}` has both `data` and a `binary_data_size`",
                t.name
            )));
        }
        let end = at
            .checked_add(n)
            .filter(|&e| e <= binary.len())
            .ok_or_else(|| {
                ApiError::BadRequest(format!(
                    "input `{}`: binary_data_size {n} runs past the {} binary bytes",
                    t.name,
                    binary.len()
                ))
            })?;
        t.data = Some(TensorData(decode(&binary[at..end], &t.datatype, &t.name)?));
        at = end;
    }
    if at != binary.len() {
        return Err(ApiError::BadRequest(format!(
            "{} binary bytes after the inputs' binary_data_size sum of {at}",
            binary.len() - at
        )));
    }
    Ok(())
}

/// Whether a `parameters` object sets the flag `key` to true (or false); absent is `None`.
pub(super) fn flag(parameters: Option<&Value>, key: &str) -> Result<Option<bool>, ApiError> {
    match parameters.and_then(|p| p.get(key)) {
        None => Ok(None),
        Some(Value::Bool(b)) => Ok(Some(*b)),
        Some(v) => Err(ApiError::BadRequest(format!(
            "parameter `{key}` must be a boolean, got {v}"
        ))),
    }
}

/// The response: all JSON, or a JSON header followed by the binary outputs, framed.
pub(super) fn respond(resp: InferResponse, binary: Vec<u8>) -> Result<Response, ApiError> {
    if binary.is_empty() && resp.outputs.iter().all(|o| o.data.is_some()) {
        return Ok(axum::Json(resp).into_response());
    }
    let json = serde_json::to_vec(&resp)
        .map_err(|e| ApiError::Internal(format!("infer response: {e}")))?;
    let n = json.len();
    let mut body = json;
    body.extend_from_slice(&binary);
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/octet-stream"),
    );
    h.insert(HEADER, HeaderValue::from(n));
    Ok(r)
}
