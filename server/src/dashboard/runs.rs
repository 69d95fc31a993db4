//! The runs under the dashboard's directory: finding them, reading them strictly, and their
//! status. Nothing here writes.
//!
//! A run directory is one holding `result.json`, `curve.jsonl` or `checkpoint/state.json`
//! (what `mpg train` and `mpg experiment` write). The walk never follows a symbolic link, so
//! nothing outside the directory is read through one; a run is named by its path relative to
//! the directory (`/`-separated), and a name a client sends is looked up in a fresh listing,
//! never joined onto a path.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use mpg_train::CurveRow;
use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;

/// Directories deeper than this under the runs directory are not searched.
const MAX_DEPTH: usize = 8;

/// Most runs listed (a directory of more is cut, and says so).
pub(crate) const MAX_RUNS: usize = 2000;

/// A run without `result.json` that wrote a file this recently is running; older, it has
/// stopped without a result (crashed or killed). Reward pretraining writes nothing for a
/// few minutes at the start, so the window is wide.
pub(crate) const RUNNING_WINDOW: Duration = Duration::from_secs(600);

/// What state a run is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Status {
    /// No `result.json` yet, and a file written within the last ten minutes.
    Running,
    /// `result.json` is there and every file of the run reads.
    Finished,
    /// A file of the run does not read (truncated, half written, not what its name says), or
    /// the run stopped without a result; `error` says which.
    Failed,
}

/// One run as the listing shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct RunSummary {
    /// The run's path relative to the runs directory, `/`-separated: its id.
    pub id: String,
    /// The experiment it belongs to: the path above `<method>/seed<k>` (`mpg experiment`) or
    /// above `<method>-s<k>` (`mpg train`'s default), else its parent; "" at the top.
    pub experiment: String,
    /// Reward method (`mpg`, `gail`, `bc`, ...), from `result.json` or the checkpoint;
    /// `null` before either exists.
    pub method: Option<String>,
    /// Env id, likewise.
    pub env: Option<String>,
    /// Training seed, likewise.
    pub seed: Option<u64>,
    /// The commit of the `mpg` that wrote the run (`result.json`'s, else the checkpoint's),
    /// when its files record one (runs of builds before it was recorded do not).
    pub commit: Option<String>,
    /// Running, finished or failed.
    pub status: Status,
    /// Why the run failed.
    pub error: Option<String>,
    /// Final success rate (`result.json`'s), finished runs only.
    pub final_success: Option<f64>,
    /// The latest evaluation's success rate and its env steps.
    pub latest_success: Option<f64>,
    /// Env steps of the last curve row.
    pub env_steps: u64,
    /// Evaluation points on the curve.
    pub evals: usize,
    /// Seconds since the run last wrote a file.
    pub idle_s: f64,
    /// Whether the reward maps can be drawn (a grid-corners or Maze2D run with a reward
    /// checkpoint).
    pub has_maps: bool,
    /// Whether an episode can be replayed: the final policy of a finished run, or the
    /// latest checkpoint's policy of one that is training.
    pub has_policy: bool,
    /// The training iteration of the policy that would be replayed, when it is a
    /// checkpoint's (`null` for a finished run's final policy).
    pub policy_iteration: Option<u64>,
}

/// File stem of a finished run's final policy (`mpg_train::SavedPolicy`).
pub(crate) const POLICY_STEM: &str = "policy";
/// File stem of a Transformer-BC run's policy (`mpg_train::transformer_bc::save`).
pub(crate) const TRANSFORMER_BC_STEM: &str = "transformer_bc_policy";

/// A run as read: its summary, where it is, and its curve rows.
pub(crate) struct Run {
    pub summary: RunSummary,
    pub dir: PathBuf,
    pub rows: Vec<CurveRow>,
    /// The checkpoint's `state.json`, when it has one that reads.
    pub state: Option<Value>,
    /// The policy to replay (the stem of its `.json` and `.safetensors`), when there is one.
    pub policy_stem: Option<PathBuf>,
}

/// Every run directory under `root`, in path order (at most [`MAX_RUNS`]); symbolic links
/// are not followed.
pub(crate) fn find_run_dirs(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    walk(root, 0, &mut out);
    out
}

fn is_run_dir(p: &Path) -> bool {
    p.join("result.json").is_file()
        || p.join("curve.jsonl").is_file()
        || p.join("checkpoint").join("state.json").is_file()
}

fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    if depth > MAX_DEPTH || out.len() >= MAX_RUNS {
        return;
    }
    if depth > 0 && is_run_dir(dir) {
        out.push(dir.to_path_buf());
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut dirs: Vec<PathBuf> = entries
        .flatten()
        // `file_type` is the entry's own (lstat): a link to a directory is not a directory.
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .map(|e| e.path())
        .filter(|p| p.file_name().is_none_or(|n| n != "checkpoint"))
        .collect();
    dirs.sort();
    for d in dirs {
        walk(&d, depth + 1, out);
    }
}

/// The id of `dir` under `root`: its relative path with `/` separators; `None` for a path
/// that is not valid UTF-8 (such a run is not listed).
pub(crate) fn run_id(root: &Path, dir: &Path) -> Option<String> {
    let rel = dir.strip_prefix(root).ok()?;
    let parts: Option<Vec<&str>> = rel.components().map(|c| c.as_os_str().to_str()).collect();
    Some(parts?.join("/"))
}

fn experiment_of(id: &str) -> String {
    let parts: Vec<&str> = id.split('/').collect();
    let last = parts.last().copied().unwrap_or("");
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let up = if last.strip_prefix("seed").is_some_and(digits) && parts.len() >= 2 {
        2
    } else {
        1
    };
    parts[..parts.len().saturating_sub(up)].join("/")
}

fn modified(p: &Path) -> Option<SystemTime> {
    std::fs::symlink_metadata(p).ok()?.modified().ok()
}

/// Whether `p` is a symbolic link (or cannot be looked at). Nothing the dashboard reads
/// may be one: a link in a run could point anywhere.
pub(crate) fn is_link(p: &Path) -> bool {
    std::fs::symlink_metadata(p).map_or(true, |m| m.file_type().is_symlink())
}

/// `fs::read` that refuses a symbolic link.
fn read_plain(p: &Path) -> std::io::Result<Vec<u8>> {
    if std::fs::symlink_metadata(p)?.file_type().is_symlink() {
        return Err(std::io::Error::other("a symbolic link (not followed)"));
    }
    std::fs::read(p)
}

/// Read and check a safetensors file's framing: the header length and the header JSON fit
/// in the file, and the data the header declares is all there (a half-written file is not).
pub(crate) fn check_safetensors(p: &Path) -> Result<(), String> {
    let bytes = read_plain(p).map_err(|e| format!("{}: {e}", p.display()))?;
    let bad = |why: &str| format!("{}: {why}", p.display());
    let n = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .ok_or_else(|| bad("shorter than a safetensors header"))?;
    let end = 8usize
        .checked_add(usize::try_from(n).map_err(|_| bad("header length"))?)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad("truncated header"))?;
    let header: serde_json::Map<String, Value> =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| bad(&format!("header: {e}")))?;
    let data = bytes.len() - end;
    for (name, t) in &header {
        if name == "__metadata__" {
            continue;
        }
        let hi = t["data_offsets"][1].as_u64().unwrap_or(u64::MAX);
        if hi > data as u64 {
            return Err(bad(&format!(
                "tensor `{name}` runs past the end (truncated)"
            )));
        }
    }
    Ok(())
}

/// Every row of a `curve.jsonl`, strictly: a line that does not parse is an error naming it.
pub(crate) fn read_curve(p: &Path) -> Result<Vec<CurveRow>, String> {
    let text = match read_plain(p).map(|b| String::from_utf8_lossy(&b).into_owned()) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(format!("curve.jsonl: {e}")),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| format!("curve.jsonl line {}: {e}", i + 1))
        })
        .collect()
}

/// `curve.csv` has its header and every line as many fields as the header.
fn check_csv(p: &Path) -> Result<(), String> {
    let text = match read_plain(p).map(|b| String::from_utf8_lossy(&b).into_owned()) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(format!("curve.csv: {e}")),
    };
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if !header.starts_with("iteration,") {
        return Err("curve.csv: no header".into());
    }
    let n = header.split(',').count();
    for (i, l) in lines.enumerate() {
        if l.split(',').count() != n {
            return Err(format!(
                "curve.csv line {}: {} fields, the header has {n} (truncated?)",
                i + 2,
                l.split(',').count()
            ));
        }
    }
    if !text.ends_with('\n') {
        return Err("curve.csv: the last line is cut".into());
    }
    Ok(())
}

fn read_json(p: &Path) -> Result<Value, String> {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let bytes = read_plain(p).map_err(|e| format!("{name}: {e}"))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{name}: {e}"))
}

/// The checkpoint's state, with its weights file and reward folder checked.
fn read_checkpoint(dir: &Path) -> Result<Option<Value>, String> {
    let ck = dir.join("checkpoint");
    let state_path = ck.join("state.json");
    if !state_path.is_file() {
        return Ok(None);
    }
    if is_link(&ck) {
        return Err("checkpoint: a symbolic link (not followed)".into());
    }
    let st = read_json(&state_path).map_err(|e| format!("checkpoint/{e}"))?;
    let weights = st["weights"]
        .as_str()
        .filter(|w| is_plain_name(w))
        .ok_or("checkpoint/state.json names no weights file")?;
    check_safetensors(&ck.join(weights))?;
    Ok(Some(st))
}

/// A file or folder name the checkpoint may name: no separator, no `..`.
pub(crate) fn is_plain_name(s: &str) -> bool {
    !s.is_empty() && s != "." && s != ".." && !s.contains(['/', '\\'])
}

/// Read the run in `dir` (id `id`). Every file it has is read strictly; the first that does
/// not read makes the run failed, with the reason, and the rest of what read is kept.
pub(crate) fn read_run(id: String, dir: &Path, now: SystemTime) -> Run {
    let mut s = RunSummary {
        experiment: experiment_of(&id),
        id,
        method: None,
        env: None,
        seed: None,
        commit: None,
        status: Status::Running,
        error: None,
        final_success: None,
        latest_success: None,
        env_steps: 0,
        evals: 0,
        idle_s: 0.0,
        has_maps: false,
        has_policy: false,
        policy_iteration: None,
    };
    let mut policy_stem = None;
    let mut errors: Vec<String> = Vec::new();
    let rows = read_curve(&dir.join("curve.jsonl")).unwrap_or_else(|e| {
        errors.push(e);
        Vec::new()
    });
    if let Err(e) = check_csv(&dir.join("curve.csv")) {
        errors.push(e);
    }
    let state = read_checkpoint(dir).unwrap_or_else(|e| {
        errors.push(e);
        None
    });
    if let Some(st) = &state {
        s.method = st["method"].as_str().map(String::from);
        s.env = st["env"].as_str().map(String::from);
        s.seed = st["config"]["seed"].as_u64();
        s.commit = st["commit"].as_str().map(String::from);
    }
    let result_path = dir.join("result.json");
    let finished = result_path.is_file();
    if finished {
        match read_json(&result_path) {
            Ok(v) => match (
                v["env"].as_str(),
                v["method"].as_str(),
                v["success_rate"].as_f64(),
            ) {
                (Some(env), Some(method), Some(succ)) => {
                    s.env = Some(env.into());
                    s.method = Some(method.into());
                    s.seed = v["seed"].as_u64();
                    s.final_success = Some(succ);
                    s.commit = v["commit"].as_str().map(String::from);
                }
                _ => errors.push("result.json: missing env, method or success_rate".into()),
            },
            Err(e) => errors.push(e),
        }
        // The trainer's policy, or a demo-conditioned baseline's that saves its own.
        let stem = [POLICY_STEM, TRANSFORMER_BC_STEM]
            .into_iter()
            .find(|n| dir.join(format!("{n}.safetensors")).is_file());
        if let Some(stem) = stem {
            let policy = dir.join(format!("{stem}.safetensors"));
            match check_safetensors(&policy) {
                Ok(()) if is_link(&dir.join(format!("{stem}.json"))) => {
                    errors.push(format!("{stem}.json: missing or a symbolic link"));
                }
                Ok(()) => {
                    s.has_policy = true;
                    policy_stem = Some(dir.join(stem));
                }
                Err(e) => errors.push(e),
            }
        }
    } else if let Some(st) = &state
        && let Some(stem) = st["policy"].as_str().filter(|p| is_plain_name(p))
    {
        // A running run's latest policy, saved with its checkpoint.
        let ck = dir.join("checkpoint");
        let weights = ck.join(format!("{stem}.safetensors"));
        match check_safetensors(&weights) {
            Ok(()) if is_link(&ck.join(format!("{stem}.json"))) => {
                errors.push(format!(
                    "checkpoint/{stem}.json: missing or a symbolic link"
                ));
            }
            Ok(()) => {
                s.has_policy = true;
                s.policy_iteration = st["iteration"].as_u64();
                policy_stem = Some(ck.join(stem));
            }
            Err(e) => errors.push(e),
        }
    }
    s.env_steps = rows.last().map_or(0, |r| r.env_steps);
    s.evals = rows.iter().filter(|r| r.eval.is_some()).count();
    s.latest_success = rows
        .iter()
        .rev()
        .find_map(|r| r.eval.as_ref().map(|e| e.success_rate));
    let newest = [
        modified(dir),
        modified(&dir.join("curve.jsonl")),
        modified(&dir.join("result.json")),
        modified(&dir.join("checkpoint").join("state.json")),
    ]
    .into_iter()
    .flatten()
    .max();
    s.idle_s = newest
        .and_then(|t| now.duration_since(t).ok())
        .map_or(0.0, |d| d.as_secs_f64());
    let family = s
        .env
        .as_deref()
        .and_then(|e| mpg_envs::registry::lookup(e).ok())
        .map(|e| e.family);
    // A reward model to draw: BC's and the env reward's checkpoints hold none.
    s.has_maps = state
        .as_ref()
        .and_then(|st| st["reward_dir"].as_str())
        .filter(|d| is_plain_name(d))
        .is_some_and(|d| {
            let model = dir.join("checkpoint").join(d).join("model");
            model
                .join(mpg_train::mpg_reward::checkpoint::MANIFEST)
                .is_file()
        })
        && matches!(
            family,
            Some(mpg_envs::Family::GridCorners | mpg_envs::Family::Maze2D)
        );
    s.status = if let Some(first) = errors.first() {
        s.error = Some(first.clone());
        Status::Failed
    } else if finished {
        Status::Finished
    } else if s.idle_s <= RUNNING_WINDOW.as_secs_f64() {
        Status::Running
    } else {
        s.error = Some(format!(
            "stopped without result.json: nothing written for {:.0} s (crashed or killed; \
             `mpg train --resume` continues it)",
            s.idle_s
        ));
        Status::Failed
    };
    Run {
        summary: s,
        dir: dir.to_path_buf(),
        rows,
        state,
        policy_stem,
    }
}

/// Every run under `root`, read.
pub(crate) fn list(root: &Path) -> Vec<Run> {
    let now = SystemTime::now();
    find_run_dirs(root)
        .into_iter()
        .filter_map(|d| Some(read_run(run_id(root, &d)?, &d, now)))
        .collect()
}

/// The run named `id`, looked up in a fresh listing of `root` (so a name that is not one of
/// its runs, `..` and absolute paths included, is never read).
pub(crate) fn find(root: &Path, id: &str) -> Option<Run> {
    let now = SystemTime::now();
    let dir = find_run_dirs(root)
        .into_iter()
        .find(|d| run_id(root, d).as_deref() == Some(id))?;
    Some(read_run(id.to_string(), &dir, now))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn experiments_are_the_path_above_the_method_and_seed() {
        assert_eq!(experiment_of("exp/mpg/seed3"), "exp");
        assert_eq!(experiment_of("mpg/seed0"), "");
        assert_eq!(experiment_of("MPG-Maze2D-v0/mpg-s0"), "MPG-Maze2D-v0");
        assert_eq!(experiment_of("one"), "");
    }

    #[test]
    fn plain_names_have_no_separator_or_dots() {
        assert!(is_plain_name("reward-00000010"));
        for bad in ["", ".", "..", "a/b", "..\\x"] {
            assert!(!is_plain_name(bad), "{bad}");
        }
    }
}
