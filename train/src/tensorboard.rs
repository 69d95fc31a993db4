//! TensorBoard event files for a run's learning curve: `<run>/tb/events.out.tfevents.*`, so
//! `tensorboard --logdir runs/` shows every run's scalars beside the CSV.
//!
//! The format is TFRecord framing (u64 LE length, masked CRC32C of the length, the data,
//! masked CRC32C of the data) around `tensorflow.Event` protobufs: a first event with
//! `file_version: "brain.Event:2"`, then one event per curve row whose `summary` holds a
//! `value { tag, simple_value }` per scalar, `step` = env steps. Only five fields of three
//! messages are ever written, so they are encoded here by hand (about 40 lines, checked
//! against the bytes TensorBoard's own writer produces) rather than through `prost`, whose
//! derive macros and build step would cost more compile time than the whole module.
//!
//! Each row is written with one `write_all` on an unbuffered file, so a killed run loses at
//! most the row being written: a torn tail, which TensorBoard's reader (and [`read_events`])
//! stop at. Nothing here feeds back into training: the run's numbers are the same with or
//! without the files.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::diagnostics;
use crate::error::{Result, TrainError};
use crate::trainer::CurveRow;

/// The folder of a run's event files, inside the run's output directory.
pub const DIR: &str = "tb";

/// `file_version` of the first event: the version TensorBoard's readers expect.
pub const FILE_VERSION: &str = "brain.Event:2";

/// The CRC32C of `data`, masked as TFRecord stores it (so a CRC of data holding CRCs is not
/// itself degenerate).
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// `data` as one TFRecord: length, masked CRC of the length, data, masked CRC of the data.
pub fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field (wire type 2).
fn bytes_field(field: u32, data: &[u8], out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 2), out);
    varint(data.len() as u64, out);
    out.extend_from_slice(data);
}

/// What an [`Event`] carries: the file version or a summary of scalars.
#[derive(Debug, Clone, PartialEq)]
pub enum What {
    /// `file_version` (the first event of a file).
    FileVersion(String),
    /// `summary`: `(tag, simple_value)` pairs.
    Scalars(Vec<(String, f32)>),
}

/// One `tensorflow.Event`, of the fields written here.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The step (env steps for scalars).
    pub step: i64,
    /// Its content.
    pub what: What,
}

impl Event {
    /// The protobuf encoding (`Event`: 1 wall_time double, 2 step int64, 3 file_version
    /// string, 5 summary; `Summary`: 1 repeated value; `Summary.Value`: 1 tag string, 2
    /// simple_value float).
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.push(1 << 3 | 1);
        out.extend_from_slice(&self.wall_time.to_le_bytes());
        out.push(2 << 3);
        varint(self.step as u64, &mut out);
        match &self.what {
            What::FileVersion(v) => bytes_field(3, v.as_bytes(), &mut out),
            What::Scalars(values) => {
                let mut summary = Vec::new();
                for (tag, v) in values {
                    let mut value = Vec::new();
                    bytes_field(1, tag.as_bytes(), &mut value);
                    value.push(2 << 3 | 5);
                    value.extend_from_slice(&v.to_le_bytes());
                    bytes_field(1, &value, &mut summary);
                }
                bytes_field(5, &summary, &mut out);
            }
        }
        out
    }

    /// Decode the fields [`Event::encode`] writes; other fields are skipped, so files of
    /// other writers decode as far as these fields go.
    pub fn decode(data: &[u8]) -> std::result::Result<Event, String> {
        let mut ev = Event {
            wall_time: 0.0,
            step: 0,
            what: What::Scalars(Vec::new()),
        };
        let mut r = Proto(data);
        while let Some((field, wire)) = r.key()? {
            match (field, wire) {
                (1, 1) => ev.wall_time = f64::from_le_bytes(r.fixed::<8>()?),
                (2, 0) => ev.step = r.varint()? as i64,
                (3, 2) => {
                    let s = std::str::from_utf8(r.bytes()?).map_err(|e| e.to_string())?;
                    ev.what = What::FileVersion(s.to_string());
                }
                (5, 2) => {
                    let mut values = Vec::new();
                    let mut s = Proto(r.bytes()?);
                    while let Some((f, w)) = s.key()? {
                        if (f, w) != (1, 2) {
                            s.skip(w)?;
                            continue;
                        }
                        let mut v = Proto(s.bytes()?);
                        let (mut tag, mut value) = (String::new(), None);
                        while let Some((f, w)) = v.key()? {
                            match (f, w) {
                                (1, 2) => {
                                    tag = std::str::from_utf8(v.bytes()?)
                                        .map_err(|e| e.to_string())?
                                        .to_string()
                                }
                                (2, 5) => value = Some(f32::from_le_bytes(v.fixed::<4>()?)),
                                (_, w) => v.skip(w)?,
                            }
                        }
                        if let Some(value) = value {
                            values.push((tag, value));
                        }
                    }
                    ev.what = What::Scalars(values);
                }
                (_, w) => r.skip(w)?,
            }
        }
        Ok(ev)
    }
}

/// A protobuf reader over a byte slice (just the wire types these messages use).
struct Proto<'a>(&'a [u8]);

impl<'a> Proto<'a> {
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        if self.0.len() < n {
            return Err("protobuf message ends inside a field".into());
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
    fn varint(&mut self) -> std::result::Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = self.take(1)?[0];
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err("protobuf varint longer than 10 bytes".into())
    }
    fn key(&mut self) -> std::result::Result<Option<(u64, u64)>, String> {
        if self.0.is_empty() {
            return Ok(None);
        }
        let k = self.varint()?;
        Ok(Some((k >> 3, k & 7)))
    }
    fn fixed<const N: usize>(&mut self) -> std::result::Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn bytes(&mut self) -> std::result::Result<&'a [u8], String> {
        let n = usize::try_from(self.varint()?).map_err(|e| e.to_string())?;
        self.take(n)
    }
    fn skip(&mut self, wire: u64) -> std::result::Result<(), String> {
        match wire {
            0 => self.varint().map(drop),
            1 => self.take(8).map(drop),
            2 => self.bytes().map(drop),
            5 => self.take(4).map(drop),
            w => Err(format!("protobuf wire type {w} is not supported")),
        }
    }
}

/// The events of a file's bytes, and whether it ended in a torn record (one cut short, as a
/// kill mid-write leaves it). A CRC mismatch or a malformed event before the end is an
/// error naming the record's offset.
pub fn read_events(bytes: &[u8]) -> std::result::Result<(Vec<Event>, bool), String> {
    let mut events = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < 12 {
            return Ok((events, true));
        }
        let len_bytes = &rest[..8];
        let crc = u32::from_le_bytes([rest[8], rest[9], rest[10], rest[11]]);
        if crc != masked_crc32c(len_bytes) {
            return Err(format!(
                "record at byte {at}: the length's CRC does not match"
            ));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().map_err(|_| "short length")?);
        let len = usize::try_from(len).map_err(|e| e.to_string())?;
        if rest.len() - 12 < len.saturating_add(4) {
            return Ok((events, true));
        }
        let data = &rest[12..12 + len];
        let dcrc = &rest[12 + len..16 + len];
        if u32::from_le_bytes([dcrc[0], dcrc[1], dcrc[2], dcrc[3]]) != masked_crc32c(data) {
            return Err(format!(
                "record at byte {at}: the data's CRC does not match"
            ));
        }
        events.push(Event::decode(data).map_err(|e| format!("record at byte {at}: {e}"))?);
        at += 16 + len;
    }
    Ok((events, false))
}

/// The scalars of a curve row, tagged as they appear in TensorBoard: `eval/` (held-out
/// evaluation, on rows that evaluated), `train/` (the rollout's episodes), `loss/`, `ppo/`,
/// `bc/weight`, `perf/` (throughput and seconds), `diagnostics/` (the reward's proximity and
/// discriminator diagnostics, [`diagnostics::KEYS`]) and `reward/` (the relabelled reward's
/// mean and every other number the reward source reported, its losses, accuracies and
/// components where it has them). Non-finite values are left out.
pub fn row_scalars(row: &CurveRow) -> Vec<(String, f32)> {
    let mut v: Vec<(String, f64)> = Vec::new();
    if let Some(e) = &row.eval {
        v.push(("eval/success_rate".into(), e.success_rate));
        v.push(("eval/success_any".into(), e.success_any));
        v.push(("eval/success_final".into(), e.success_final));
        v.push(("eval/return".into(), e.mean_return));
        v.push(("eval/episode_length".into(), e.mean_length));
    }
    v.push(("train/episodes".into(), row.train_episodes as f64));
    if let Some(s) = row.train_success {
        v.push(("train/success_rate".into(), s));
    }
    if let Some(r) = row.train_return {
        v.push(("train/return".into(), r));
    }
    // The pre-training evaluation row has no rollout or update behind it: only its
    // evaluation, the BC weight and the clock are figures.
    let trained = row.iteration > 0;
    if trained {
        for (k, x) in [
            ("reward/mean", row.reward_mean),
            ("loss/policy", row.policy_loss),
            ("loss/value", row.value_loss),
            ("loss/entropy", row.entropy),
            ("loss/bc", row.bc_loss),
            ("loss/bound", row.bound_loss),
            ("ppo/approx_kl", row.approx_kl),
            ("ppo/clip_fraction", row.clip_fraction),
            ("ppo/grad_norm_policy", row.grad_norm_policy),
            ("ppo/grad_norm_critic", row.grad_norm_critic),
            ("perf/env_steps_per_s", row.env_steps_per_s),
            ("perf/rollout_s", row.rollout_s),
            ("perf/reward_s", row.reward_s),
            ("perf/update_s", row.update_s),
        ] {
            v.push((k.into(), x));
        }
    }
    v.push(("bc/weight".into(), row.bc_weight));
    v.push(("perf/wall_clock_s".into(), row.wall_clock_s));
    for (k, x) in &row.reward_stats {
        let x = match x {
            serde_json::Value::Number(n) => n.as_f64(),
            serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
            _ => None,
        };
        let Some(x) = x else { continue };
        let group = if diagnostics::KEYS.contains(&k.as_str()) {
            "diagnostics"
        } else {
            "reward"
        };
        v.push((format!("{group}/{k}"), x));
    }
    v.into_iter()
        .filter(|(_, x)| x.is_finite())
        .map(|(k, x)| (k, x as f32))
        .collect()
}

/// An open event file: one per session of a run (a resumed run adds a file; TensorBoard
/// reads a folder's files in order, and drops what a restart wrote again at earlier steps).
pub struct Writer {
    file: File,
    path: PathBuf,
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// This machine's name for the file name (TensorBoard's writers put it there too), reduced
/// to characters every file system takes.
fn hostname() -> String {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .unwrap_or_default();
    let h: String = raw
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .collect();
    if h.is_empty() { "localhost".into() } else { h }
}

impl Writer {
    /// A new event file in `dir` (created if missing), named
    /// `events.out.tfevents.<secs>.<host>.<pid>.<n>` as TensorBoard's writers name theirs, with
    /// the file-version event written.
    pub fn create(dir: &Path) -> Result<Writer> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        let wall = now();
        let stem = format!(
            "events.out.tfevents.{}.{}.{}",
            wall as u64,
            hostname(),
            std::process::id()
        );
        for n in 0..1000 {
            let path = dir.join(format!("{stem}.{n}"));
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => {
                    let mut w = Writer { file, path };
                    w.write(&Event {
                        wall_time: wall,
                        step: 0,
                        what: What::FileVersion(FILE_VERSION.into()),
                    })?;
                    return Ok(w);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(TrainError::io(path, e)),
            }
        }
        Err(TrainError::InvalidInput(format!(
            "{}: 1000 event files named {stem}.* already exist",
            dir.display()
        )))
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append one event: a single write of its whole record, reaching the OS before this
    /// returns.
    pub fn write(&mut self, ev: &Event) -> Result<()> {
        self.file
            .write_all(&frame(&ev.encode()))
            .map_err(|e| TrainError::io(&self.path, e))
    }

    /// Append a curve row's scalars ([`row_scalars`]) at step = its env steps.
    pub fn write_row(&mut self, row: &CurveRow) -> Result<()> {
        self.write(&Event {
            wall_time: now(),
            step: i64::try_from(row.env_steps).unwrap_or(i64::MAX),
            what: What::Scalars(row_scalars(row)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::EvalStats;

    // The mask written as TensorFlow's crc32c.h writes it, against our `rotate_right`.
    #[allow(clippy::manual_rotate)]
    #[test]
    fn crc32c_matches_the_check_value_and_the_mask_is_tfrecords() {
        // The CRC-32C check value (RFC 3720, B.4: "123456789").
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        let c = crc32c::crc32c(b"abc");
        assert_eq!(
            masked_crc32c(b"abc"),
            ((c >> 15) | (c << 17)).wrapping_add(0xa282_ead8)
        );
    }

    /// The bytes TensorBoard's own writer makes for the same two events (tensorboard 2.21:
    /// `RecordWriter` over `event_pb2.Event(wall_time=1.5, step=300, summary=…)`.SerializeToString()`), so the encoding
    /// is TensorBoard's and not only self-consistent.
    #[test]
    fn records_are_the_bytes_tensorboard_writes() {
        let version = Event {
            wall_time: 1.5,
            step: 0,
            what: What::FileVersion(FILE_VERSION.into()),
        };
        let scalar = Event {
            wall_time: 1.5,
            step: 300,
            what: What::Scalars(vec![("eval/success_rate".into(), 0.25)]),
        };
        let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
        // TensorBoard leaves `step` out when it is 0 (proto3's default); writing it is the
        // same message, so only the scalar event's record is compared whole.
        assert_eq!(hex(&frame(&scalar.encode())), KNOWN_SCALAR_RECORD);
        assert_eq!(Event::decode(&version.encode()).unwrap(), version);
        let known = (0..KNOWN_VERSION_EVENT.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&KNOWN_VERSION_EVENT[i..i + 2], 16).unwrap())
            .collect::<Vec<_>>();
        assert_eq!(Event::decode(&known).unwrap(), version);
    }

    const KNOWN_SCALAR_RECORD: &str = "2800000000000000ff70164a09000000000000f83f10ac022a1a0a180a11\
        6576616c2f737563636573735f72617465150000803ecc5c9968";
    const KNOWN_VERSION_EVENT: &str = "09000000000000f83f1a0d627261696e2e4576656e743a32";

    fn row() -> CurveRow {
        let mut r = CurveRow {
            iteration: 3,
            env_steps: 768,
            wall_clock_s: 2.5,
            env_steps_per_s: 1234.5,
            eval: Some(EvalStats {
                episodes: 4,
                success_rate: 0.75,
                success_any: 0.75,
                success_final: 0.5,
                mean_return: -3.25,
                mean_length: 41.0,
                seed: 7,
            }),
            train_success: Some(0.5),
            bc_weight: 0.9,
            policy_loss: f64::NAN,
            ..CurveRow::default()
        };
        r.reward_stats.insert("disc_loss".into(), 0.5.into());
        r.reward_stats.insert("warmup".into(), false.into());
        r.reward_stats
            .insert("prox_rank_expert".into(), 0.875.into());
        r.reward_stats.insert("note".into(), "text".into());
        r
    }

    #[test]
    fn a_row_becomes_its_scalars() {
        let s = row_scalars(&row());
        let get = |k: &str| s.iter().find(|(t, _)| t == k).map(|p| p.1);
        assert_eq!(get("eval/success_rate"), Some(0.75));
        assert_eq!(get("eval/return"), Some(-3.25));
        assert_eq!(get("eval/episode_length"), Some(41.0));
        assert_eq!(get("train/success_rate"), Some(0.5));
        assert_eq!(get("train/return"), None, "no episode return in the row");
        assert_eq!(get("bc/weight"), Some(0.9f64 as f32));
        assert_eq!(get("perf/env_steps_per_s"), Some(1234.5));
        assert_eq!(get("reward/disc_loss"), Some(0.5));
        assert_eq!(get("reward/warmup"), Some(0.0));
        assert_eq!(get("diagnostics/prox_rank_expert"), Some(0.875));
        assert_eq!(get("loss/policy"), None, "NaN is left out");
        assert!(!s.iter().any(|(t, _)| t.ends_with("note")));
        let first = CurveRow {
            eval: row().eval,
            ..CurveRow::default()
        };
        let s0 = row_scalars(&first);
        assert!(!s0.iter().any(|(t, _)| t.starts_with("loss/")), "{s0:?}");
    }

    #[test]
    fn a_file_reads_back_and_survives_a_torn_tail() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::create(&dir.path().join(DIR)).unwrap();
        let name = w.path().file_name().unwrap().to_str().unwrap().to_string();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        w.write_row(&row()).unwrap();
        let mut r2 = row();
        r2.env_steps = 1024;
        w.write_row(&r2).unwrap();
        // A second writer in the same folder in the same second gets its own file.
        let w2 = Writer::create(&dir.path().join(DIR)).unwrap();
        assert_ne!(w2.path(), w.path());
        let bytes = std::fs::read(w.path()).unwrap();
        let (ev, torn) = read_events(&bytes).unwrap();
        assert!(!torn);
        assert_eq!(ev.len(), 3);
        assert_eq!(ev[0].what, What::FileVersion(FILE_VERSION.into()));
        assert_eq!((ev[1].step, ev[2].step), (768, 1024));
        assert_eq!(ev[1].what, What::Scalars(row_scalars(&row())));
        assert!(ev[1].wall_time > 1.6e9);
        // A kill mid-record: every whole record still reads.
        for cut in [bytes.len() - 1, bytes.len() - 20, bytes.len() - 7] {
            let (ev, torn) = read_events(&bytes[..cut]).unwrap();
            assert!(torn);
            assert_eq!(ev.len(), 2);
        }
        // A flipped bit is an error, not a silent misread.
        let mut bad = bytes.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 1;
        assert!(read_events(&bad).is_err());
    }
}
