//! The observe log, `observed.f32`: every transition `observe` acknowledged, one fixed-size
//! row of little-endian `f32`s each (`obs`, `action`, `next_obs`, `done`), appended and fsynced
//! before the reply.
//!
//! The log holds whole rows only. An append that fails (a full disk, a size limit) is cut back
//! to the last whole row before the error is answered, and an append first cuts off any tail a
//! crash left, so a later row never starts mid-row. Replay ([`parse_log`]) keeps whole rows,
//! reports a torn tail, and refuses a row that no `observe` could have logged (a non-finite
//! value, `done` outside {0, 1}): such a log was corrupted, and training on it would be wrong.

use std::io::Write;
use std::path::Path;

use crate::ApiError;
use crate::error::io_error;

/// Name of the log in a model's directory.
pub(super) const LOG_FILE: &str = "observed.f32";

/// A log's rows, split into the model's inputs.
#[derive(Debug, Default, PartialEq)]
pub struct LogRows {
    /// `rows × obs_dim`.
    pub obs: Vec<f32>,
    /// `rows × act_dim`.
    pub act: Vec<f32>,
    /// `rows × obs_dim`.
    pub next: Vec<f32>,
    /// One 0/1 per row.
    pub done: Vec<f32>,
    /// Bytes after the last whole row (a torn append), not part of any row.
    pub torn_bytes: usize,
}

/// Floats in one row of a model with these dims.
pub(super) fn row_floats(od: usize, ad: usize) -> usize {
    2 * od + ad + 1
}

/// Split the bytes of an observe log of a model with `od` observation and `ad` action values
/// into whole rows; a partial last row is counted in `torn_bytes`, not returned. A row with a
/// non-finite value or a `done` other than 0 or 1 is an error naming the row.
pub fn parse_log(bytes: &[u8], od: usize, ad: usize) -> Result<LogRows, String> {
    let rf = row_floats(od, ad);
    let row_bytes = 4 * rf;
    let rows = bytes.len() / row_bytes;
    let mut out = LogRows {
        obs: Vec::with_capacity(rows * od),
        act: Vec::with_capacity(rows * ad),
        next: Vec::with_capacity(rows * od),
        done: Vec::with_capacity(rows),
        torn_bytes: bytes.len() % row_bytes,
    };
    let mut row = vec![0.0f32; rf];
    for (r, chunk) in bytes.chunks_exact(row_bytes).enumerate() {
        for (v, c) in row.iter_mut().zip(chunk.chunks_exact(4)) {
            *v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        if let Some(i) = row.iter().position(|v| !v.is_finite()) {
            return Err(format!("row {r}: value {i} is {}", row[i]));
        }
        let done = row[rf - 1];
        if done != 0.0 && done != 1.0 {
            return Err(format!("row {r}: done is {done}, not 0 or 1"));
        }
        out.obs.extend_from_slice(&row[..od]);
        out.act.extend_from_slice(&row[od..od + ad]);
        out.next.extend_from_slice(&row[od + ad..2 * od + ad]);
        out.done.push(done);
    }
    Ok(out)
}

/// Rows as the log's bytes.
pub(super) fn encode_rows(
    obs: &[f32],
    act: &[f32],
    next: &[f32],
    done: &[f32],
    od: usize,
    ad: usize,
) -> Vec<u8> {
    let n = done.len();
    let mut bytes = Vec::with_capacity(n * row_floats(od, ad) * 4);
    for i in 0..n {
        for v in obs[i * od..(i + 1) * od]
            .iter()
            .chain(&act[i * ad..(i + 1) * ad])
            .chain(&next[i * od..(i + 1) * od])
            .chain(std::iter::once(&done[i]))
        {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

/// Append `bytes` (whole rows) to the log at `path`, whose acknowledged part is `len` bytes,
/// and fsync it. Whatever lies past `len` (a tail a crash or a failed append left) is cut off
/// first; if the append fails, the log is cut back to `len` before the error returns.
pub(super) fn append(path: &Path, len: u64, bytes: &[u8]) -> Result<(), ApiError> {
    let io = io_error(path);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .truncate(false)
        .open(path)
        .map_err(&io)?;
    let on_disk = f.metadata().map_err(&io)?.len();
    if on_disk != len {
        f.set_len(len).map_err(&io)?;
    }
    use std::io::Seek;
    let written = f
        .seek(std::io::SeekFrom::Start(len))
        .and_then(|_| f.write_all(bytes))
        .and_then(|()| f.sync_data());
    if let Err(e) = written {
        // Cut back to the last acknowledged row; should that fail too, the next append or
        // replay drops the tail.
        if f.set_len(len).and_then(|()| f.sync_data()).is_err() {
            tracing::error!(log = %path.display(), "could not cut a failed append back");
        }
        return Err(io(e));
    }
    Ok(())
}

/// Cut the log at `path` back to `len` bytes (undoing an append the model then refused).
pub(super) fn truncate(path: &Path, len: u64) -> Result<(), ApiError> {
    let io = io_error(path);
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(&io)?;
    f.set_len(len).and_then(|()| f.sync_data()).map_err(&io)
}
