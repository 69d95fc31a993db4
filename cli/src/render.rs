//! `mpg render`: look at an episode — a PNG of one frame or an animated GIF of the episode.

use std::path::{Path, PathBuf};

use crate::{CliError, CliResult, PolicyChoice};

/// Arguments of `mpg render`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment id.
    id: String,
    /// `expert`, `random`, or a saved policy (a run's `policy.safetensors`).
    #[arg(long, default_value = "expert")]
    policy: String,
    /// Reset seed of the env and the policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output file: `.png` (the frame at `--step`, default the last) or `.gif` (the episode).
    #[arg(long)]
    out: PathBuf,
    /// Frame size in pixels.
    #[arg(long, default_value_t = 256)]
    width: u32,
    /// Frame size in pixels.
    #[arg(long, default_value_t = 256)]
    height: u32,
    /// Steps to run at most (default: the horizon).
    #[arg(long)]
    steps: Option<u32>,
    /// For `.png`: the step to draw (0 is the reset state).
    #[arg(long)]
    step: Option<u32>,
    /// For `.gif`: keep every k-th frame.
    #[arg(long, default_value_t = 4)]
    every: u32,
    /// Env options as JSON.
    #[arg(long)]
    options: Option<String>,
}

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> CliResult {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let err = |e: png::EncodingError| CliError::Usage(format!("png: {e}"));
    let mut wr = enc.write_header().map_err(err)?;
    wr.write_image_data(rgb).map_err(err)?;
    wr.finish().map_err(err)?;
    mpg_envs::dataset::write_atomic(path, &bytes)?;
    Ok(())
}

/// Render.
pub fn run(a: Args) -> CliResult {
    let ext = a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext != "png" && ext != "gif" {
        return Err(CliError::Usage(format!(
            "--out must end in .png or .gif, not `{}`",
            a.out.display()
        )));
    }
    if a.width == 0 || a.height == 0 || a.width > 2048 || a.height > 2048 {
        return Err(CliError::Usage(
            "--width and --height must be within 1..=2048".into(),
        ));
    }
    let o = crate::parse_options(&a.options)?;
    let mut env = mpg_envs::make(&a.id, &o)?;
    let spec = env.spec().clone();
    let mut pol = PolicyChoice::parse(&a.policy)?.make(env.as_ref())?;
    let (w, h) = (a.width, a.height);
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut act = vec![0.0; spec.act_dim()];
    let mut frame = vec![0u8; w as usize * h as usize * 3];
    env.reset(Some(a.seed), &mut obs)?;
    pol.reset(a.seed);
    let steps = a.steps.unwrap_or(spec.horizon);
    let every = a.every.max(1);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    env.render_rgb(w, h, &mut frame)?;
    if ext == "gif" {
        frames.push(frame.clone());
    }
    let mut success = false;
    let mut t = 0;
    while t < steps {
        if ext == "png" && a.step == Some(t) {
            break;
        }
        pol.act(&obs, &mut act)?;
        let out = env.step(&act, &mut obs)?;
        t += 1;
        success |= out.success;
        if ext == "gif" && t % every == 0 {
            env.render_rgb(w, h, &mut frame)?;
            frames.push(frame.clone());
        }
        if out.terminated || out.truncated {
            break;
        }
    }
    env.render_rgb(w, h, &mut frame)?;
    if ext == "png" {
        write_png(&a.out, w, h, &frame)?;
    } else {
        frames.push(frame);
        let mut bytes = Vec::new();
        {
            let gerr = |e: gif::EncodingError| CliError::Usage(format!("gif: {e}"));
            let mut enc = gif::Encoder::new(&mut bytes, w as u16, h as u16, &[]).map_err(gerr)?;
            enc.set_repeat(gif::Repeat::Infinite).map_err(gerr)?;
            for f in &frames {
                // Speed 10 of 30: a good-enough palette without a long quantisation per frame.
                let mut g = gif::Frame::from_rgb_speed(w as u16, h as u16, f, 10);
                g.delay = 4;
                enc.write_frame(&g).map_err(gerr)?;
            }
        }
        mpg_envs::dataset::write_atomic(&a.out, &bytes)?;
    }
    println!(
        "{}: {} steps, success={success}, wrote {}",
        spec.id,
        t,
        a.out.display()
    );
    Ok(())
}
