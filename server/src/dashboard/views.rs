//! What the dashboard computes from a run's files rather than reads: the reward maps of its
//! latest reward checkpoint (the maps `mpg heatmap --checkpoint` draws, through the same
//! `mpg_reward::oracle` functions) and one episode of its saved policy (the frames
//! `mpg render --policy` draws, through the env's own `render_rgb`).

use std::path::Path;

use mpg_train::mpg_reward::{checkpoint, oracle};
use serde::Serialize;
use utoipa::ToSchema;

use super::runs::{Run, is_plain_name};

/// The reward maps of a run's latest checkpoint.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct Maps {
    /// The run.
    pub run: String,
    /// Env id.
    pub env: String,
    /// Reward method of the checkpoint.
    pub method: String,
    /// The checkpoint's PPO iteration.
    pub iteration: u64,
    /// The checkpoint's reward folder (`checkpoint/<reward_dir>/model`).
    pub reward_dir: String,
    /// `d(s, a)` per cell, rows top to bottom; `null` for a wall (Maze2D).
    pub discriminator: Vec<Vec<Option<f32>>>,
    /// `p(s)` per cell, likewise.
    pub proximity: Vec<Vec<Option<f32>>>,
    /// The largest finite proximity (the colour scale's top; at least 1e-6).
    pub proximity_max: f32,
}

/// Compute the reward maps of `run`'s latest checkpoint.
pub(crate) fn maps(run: &Run) -> Result<Maps, String> {
    let st = run.state.as_ref().ok_or("the run has no checkpoint yet")?;
    let reward_dir = st["reward_dir"]
        .as_str()
        .filter(|d| is_plain_name(d))
        .ok_or("checkpoint/state.json names no reward folder")?;
    let dir = run.dir.join("checkpoint").join(reward_dir).join("model");
    if !run.summary.has_maps {
        return Err("the run's checkpoint holds no reward model to draw (or it is a link)".into());
    }
    let model = checkpoint::load(&dir).map_err(|e| format!("reward checkpoint: {e}"))?;
    let maps = match model.spec().family {
        mpg_envs::Family::GridCorners => oracle::grid_maps(&model),
        mpg_envs::Family::Maze2D => oracle::maze_maps(&model),
        _ => {
            return Err(format!(
                "{} is neither a grid-corners nor a Maze2D env; maps are drawn over their cells",
                model.spec().id
            ));
        }
    }
    .map_err(|e| e.to_string())?;
    // JSON has no NaN: walls go out as null.
    let cells = |m: &[Vec<f32>]| -> Vec<Vec<Option<f32>>> {
        m.iter()
            .map(|r| r.iter().map(|v| v.is_finite().then_some(*v)).collect())
            .collect()
    };
    let proximity_max = maps
        .proximity
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max)
        .max(1e-6);
    Ok(Maps {
        run: run.summary.id.clone(),
        env: model.spec().id.clone(),
        method: model.method().to_string(),
        iteration: st["iteration"].as_u64().unwrap_or(0),
        reward_dir: reward_dir.to_string(),
        discriminator: cells(&maps.discriminator),
        proximity: cells(&maps.proximity),
        proximity_max,
    })
}

/// Frame size of the replayed episode, pixels.
const FRAME: u32 = 128;
/// Most frames of an episode sent (every k-th step is kept to stay under it).
const MAX_FRAMES: u32 = 60;

/// One episode of a run's saved policy as frames.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct Episode {
    /// The run.
    pub run: String,
    /// Env id.
    pub env: String,
    /// Reset seed: the first seed of the run's evaluations (`train.eval.seed`), so the
    /// episode is the first one of its final evaluation, replayed.
    pub seed: u64,
    /// Steps taken.
    pub steps: u32,
    /// Whether the episode succeeded.
    pub success: bool,
    /// The training iteration of the replayed policy when it is a running run's latest
    /// checkpoint's; `null` for a finished run's final policy.
    pub iteration: Option<u64>,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Frames in the sheet.
    pub frames: u32,
    /// One frame kept every this many steps (the first and the last are always kept).
    pub every: u32,
    /// The frames as one PNG, stacked top to bottom, base64.
    pub sheet_png: String,
}

/// Replay one episode of `run`'s saved policy (deterministic, as the evaluation acts).
pub(crate) fn episode(run: &Run) -> Result<Episode, String> {
    let Some(stem) = run.policy_stem.as_ref().filter(|_| run.summary.has_policy) else {
        return Err(
            "the run has no policy to replay yet (one is saved with each checkpoint \
                    and at the end)"
                .into(),
        );
    };
    let is_tbc =
        stem.file_name().and_then(|n| n.to_str()) == Some(super::runs::TRANSFORMER_BC_STEM);
    let (mut pol, env_id, options): (Box<dyn mpg_envs::Policy>, String, mpg_envs::EnvOptions) =
        if is_tbc {
            let (p, env, options) =
                mpg_train::transformer_bc::load(stem).map_err(|e| e.to_string())?;
            (Box::new(p), env, options)
        } else {
            let p = mpg_train::SavedPolicy::load(stem).map_err(|e| e.to_string())?;
            let (env, options) = (p.env().to_string(), p.options().clone());
            (Box::new(p), env, options)
        };
    let seed = match (&run.summary.policy_iteration, &run.state) {
        (Some(_), Some(st)) => st["config"]["eval"]["seed"]
            .as_u64()
            .unwrap_or(mpg_train::EVAL_SEED),
        _ => eval_seed(&run.dir.join("result.json")),
    };
    let mut env = mpg_envs::make(&env_id, &options).map_err(|e| e.to_string())?;
    let spec = env.spec().clone();
    let (w, h) = (FRAME, FRAME);
    let every = spec.horizon.div_ceil(MAX_FRAMES).max(1);
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut act = vec![0.0; spec.act_dim()];
    let mut frame = vec![0u8; (w * h * 3) as usize];
    let mut sheet = Vec::new();
    let err = |e: mpg_envs::EnvError| e.to_string();
    env.reset(Some(seed), &mut obs).map_err(err)?;
    pol.reset(seed);
    env.render_rgb(w, h, &mut frame).map_err(err)?;
    sheet.extend_from_slice(&frame);
    let (mut t, mut success, mut last_kept) = (0u32, false, 0u32);
    while t < spec.horizon {
        pol.act(&obs, &mut act).map_err(err)?;
        let out = env.step(&act, &mut obs).map_err(err)?;
        t += 1;
        success |= out.success;
        let end = out.terminated || out.truncated;
        if t % every == 0 || end {
            env.render_rgb(w, h, &mut frame).map_err(err)?;
            sheet.extend_from_slice(&frame);
            last_kept = t;
        }
        if end {
            break;
        }
    }
    if last_kept != t {
        env.render_rgb(w, h, &mut frame).map_err(err)?;
        sheet.extend_from_slice(&frame);
    }
    let frames = (sheet.len() / frame.len()) as u32;
    Ok(Episode {
        run: run.summary.id.clone(),
        env: spec.id.clone(),
        seed,
        steps: t,
        success,
        iteration: run.summary.policy_iteration,
        width: w,
        height: h,
        frames,
        every,
        sheet_png: base64(&png_bytes(w, h * frames, &sheet)?),
    })
}

/// `train.eval.seed` of a result file (the trainer's `config`), or the trainer's default.
fn eval_seed(result: &Path) -> u64 {
    std::fs::read(result)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["config"]["eval"]["seed"].as_u64())
        .unwrap_or(mpg_train::EVAL_SEED)
}

fn png_bytes(w: u32, h: u32, rgb: &[u8]) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| e.to_string())?;
    wr.write_image_data(rgb).map_err(|e| e.to_string())?;
    wr.finish().map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// Standard base64 with padding (RFC 4648), for the PNG inside JSON.
pub(crate) fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if i <= c.len() {
                s.push(A[(n >> shift & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_matches_the_rfc_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (plain, enc) in cases {
            assert_eq!(super::base64(plain.as_bytes()), enc);
        }
    }
}
