//! [`VecEnv`]: N copies of one environment, stepped together.
//!
//! Outputs live in contiguous struct-of-arrays buffers owned by the VecEnv (allocated once), so
//! a step allocates nothing per env and the front doors copy whole arrays out. Envs are stepped
//! in one contiguous chunk per thread (the caller's thread takes the first, a persistent rayon
//! pool the others), or all serially on the caller's thread, whichever the VecEnv has measured
//! to be faster for this env on this machine: the pool's wake-ups cost tens of microseconds
//! per step on a virtual machine, which may be more than the batch saves, and which mode wins
//! differs from one machine to the next. Both modes are timed as the VecEnv runs — the slower one in short bursts now and then, so a
//! change of load is noticed — and give bit-identical results.

use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::env::Env;
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::spec::EnvSpec;

/// What happens to an env whose episode ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoReset {
    /// Gymnasium's default and EnvPool's behaviour: the step *after* the end resets the env,
    /// ignores its action, and returns the first observation with reward 0 and both flags false.
    #[default]
    NextStep,
    /// Reset inside the ending step: `obs` holds the new episode's first observation, the
    /// last observation of the old one is in `final_obs` (flagged by `has_final`).
    SameStep,
    /// No autoreset: an ended env must be reset with [`VecEnv::reset_masked`].
    Disabled,
}

/// The most worker threads a [`VecEnv`] may ask for; more is an error in every front door
/// (the pool spawns them all, and a thread per core is what the default `0` gives).
pub const MAX_THREADS: usize = 256;

/// How a [`VecEnv`] runs.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VecEnvConfig {
    /// Autoreset mode.
    pub autoreset: AutoReset,
    /// Worker threads; 0 means one per core; at most [`MAX_THREADS`].
    pub num_threads: usize,
    /// Force the serial path (`Some(true)`) or the pool (`Some(false)`); `None` decides from
    /// the measured cost of a step.
    pub serial: Option<bool>,
}

/// The output buffers of a [`VecEnv`], each row-major with one row per env.
#[derive(Debug, Clone, Default)]
pub struct VecBuffers {
    /// `num_envs × obs_dim`.
    pub obs: Vec<f32>,
    /// `num_envs`.
    pub rewards: Vec<f32>,
    /// `num_envs`.
    pub terminated: Vec<bool>,
    /// `num_envs`.
    pub truncated: Vec<bool>,
    /// `num_envs`.
    pub success: Vec<bool>,
    /// `num_envs × info_dim`: the extra info values (`spec.info_keys`).
    pub info: Vec<f32>,
    /// `num_envs × obs_dim`; a row is meaningful only where `has_final` is set (SAME_STEP).
    pub final_obs: Vec<f32>,
    /// `num_envs × info_dim`, as `final_obs`.
    pub final_info: Vec<f32>,
    /// `num_envs`: this step ended the env's episode and reset it (SAME_STEP).
    pub has_final: Vec<bool>,
    /// `num_envs`: this step was the reset of an ended env and ignored its action (NEXT_STEP).
    pub was_reset: Vec<bool>,
}

struct Slot {
    env: Box<dyn Env>,
    pending_reset: bool,
}

/// The worker threads of a [`VecEnv`] (shared by every VecEnv of its thread count).
///
/// A parallel step from a thread outside the pool hands the pool its chunks and sleeps
/// until they are done, which costs more per step than a step from one of the pool's own
/// threads, which steps its own chunk and offers the rest to the others. A rollout of small
/// steps pays that every step, so it runs on the pool: [`StepPool::install`].
#[derive(Clone)]
pub struct StepPool(Arc<rayon::ThreadPool>);

impl StepPool {
    /// Run `f` on one of the pool's threads (in place when already on one) and return its
    /// result.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        if self.0.current_thread_index().is_some() {
            f()
        } else {
            self.0.install(f)
        }
    }
}

/// N envs of one id, stepped together. See the module docs.
pub struct VecEnv {
    slots: Vec<Slot>,
    spec: EnvSpec,
    config: VecEnvConfig,
    pool: Arc<rayon::ThreadPool>,
    threads: usize,
    buf: VecBuffers,
    clock: ModeClock,
    started: bool,
}

/// A burst of the slower mode starts once the batches since the last one took this many
/// times the burst's expected cost: probing costs at most ~1/PROBE_RATIO of the run.
const PROBE_RATIO: f64 = 64.0;
/// Steps of such a burst; the first is not timed (it pays for waking the pool, or for the
/// caches it left cold, which a steady run of the mode does not).
const PROBE_BURST: u32 = 8;

/// Running per-batch wall times of the serial and the parallel path, and which one the next
/// step takes.
#[derive(Debug, Default, Clone)]
struct ModeClock {
    /// Exponential averages of nanoseconds per batch; 0 until measured.
    serial_ns: f64,
    parallel_ns: f64,
    /// Nanoseconds of the faster mode's batches since the last burst.
    since_probe_ns: f64,
    /// Steps left in a burst of the slower mode, and that mode.
    burst: u32,
    burst_serial: bool,
    /// The step being timed belongs to a burst.
    probing: bool,
}

impl ModeClock {
    /// The mode of the next step and whether its time counts.
    fn choose(&mut self) -> (bool, bool) {
        self.probing = false;
        if self.serial_ns == 0.0 {
            return (true, true);
        }
        if self.parallel_ns == 0.0 && self.burst == 0 {
            self.burst = PROBE_BURST;
            self.burst_serial = false;
            self.since_probe_ns = 0.0;
        }
        let faster = self.serial_ns <= self.parallel_ns;
        let slower = self.serial_ns.max(self.parallel_ns);
        if self.burst == 0 && self.since_probe_ns >= PROBE_RATIO * PROBE_BURST as f64 * slower {
            self.burst = PROBE_BURST;
            self.burst_serial = !faster;
            self.since_probe_ns = 0.0;
        }
        if self.burst > 0 {
            let timed = self.burst < PROBE_BURST;
            self.burst -= 1;
            self.probing = true;
            return (self.burst_serial, timed);
        }
        (faster, true)
    }

    fn record(&mut self, serial: bool, ns: f64) {
        if !self.probing {
            self.since_probe_ns += ns;
        }
        let v = if serial {
            &mut self.serial_ns
        } else {
            &mut self.parallel_ns
        };
        // A burst's few samples must be able to overturn the estimate; the steady mode's
        // many samples are averaged more slowly so that one slow step does not flip it.
        let a = if self.probing { 0.3 } else { 0.05 };
        *v = if *v == 0.0 {
            ns
        } else {
            (1.0 - a) * *v + a * ns
        };
    }
}

type PoolRegistry = Mutex<Vec<(usize, Arc<rayon::ThreadPool>)>>;

/// One pool per thread count, kept for the life of the process: VecEnvs come and go (a
/// Python user may make hundreds), threads should not.
fn shared_pool(threads: usize) -> Result<Arc<rayon::ThreadPool>> {
    static POOLS: OnceLock<PoolRegistry> = OnceLock::new();
    let pools = POOLS.get_or_init(|| Mutex::new(Vec::new()));
    let mut pools = pools
        .lock()
        .map_err(|_| EnvError::State("thread pool registry poisoned".into()))?;
    if let Some((_, p)) = pools.iter().find(|(n, _)| *n == threads) {
        return Ok(p.clone());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("mpg-vecenv-{i}"))
        .build()
        .map_err(|e| EnvError::State(format!("could not start the thread pool: {e}")))?;
    let pool = Arc::new(pool);
    pools.push((threads, pool.clone()));
    Ok(pool)
}

/// Mutable views of one contiguous range of envs and their output rows.
struct Chunk<'a> {
    start: usize,
    slots: &'a mut [Slot],
    obs: &'a mut [f32],
    rewards: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    success: &'a mut [bool],
    info: &'a mut [f32],
    final_obs: &'a mut [f32],
    final_info: &'a mut [f32],
    has_final: &'a mut [bool],
    was_reset: &'a mut [bool],
}

impl<'a> Chunk<'a> {
    fn split(self, n: usize, od: usize, id: usize) -> (Chunk<'a>, Chunk<'a>) {
        let (s0, s1) = self.slots.split_at_mut(n);
        let (o0, o1) = self.obs.split_at_mut(n * od);
        let (r0, r1) = self.rewards.split_at_mut(n);
        let (te0, te1) = self.terminated.split_at_mut(n);
        let (tr0, tr1) = self.truncated.split_at_mut(n);
        let (su0, su1) = self.success.split_at_mut(n);
        let (i0, i1) = self.info.split_at_mut(n * id);
        let (f0, f1) = self.final_obs.split_at_mut(n * od);
        let (fi0, fi1) = self.final_info.split_at_mut(n * id);
        let (h0, h1) = self.has_final.split_at_mut(n);
        let (w0, w1) = self.was_reset.split_at_mut(n);
        (
            Chunk {
                start: self.start,
                slots: s0,
                obs: o0,
                rewards: r0,
                terminated: te0,
                truncated: tr0,
                success: su0,
                info: i0,
                final_obs: f0,
                final_info: fi0,
                has_final: h0,
                was_reset: w0,
            },
            Chunk {
                start: self.start + n,
                slots: s1,
                obs: o1,
                rewards: r1,
                terminated: te1,
                truncated: tr1,
                success: su1,
                info: i1,
                final_obs: f1,
                final_info: fi1,
                has_final: h1,
                was_reset: w1,
            },
        )
    }

    fn step(
        &mut self,
        mode: AutoReset,
        actions: &[f32],
        od: usize,
        ad: usize,
        id: usize,
    ) -> Result<()> {
        for (j, slot) in self.slots.iter_mut().enumerate() {
            let i = self.start + j;
            let obs = &mut self.obs[j * od..(j + 1) * od];
            let info = &mut self.info[j * id..(j + 1) * id];
            self.has_final[j] = false;
            self.was_reset[j] = false;
            if slot.pending_reset {
                // NEXT_STEP: this step is the reset; the action is ignored.
                slot.env.reset(None, obs)?;
                slot.env.info(info)?;
                slot.pending_reset = false;
                self.rewards[j] = 0.0;
                self.terminated[j] = false;
                self.truncated[j] = false;
                self.success[j] = false;
                self.was_reset[j] = true;
                continue;
            }
            let out = slot.env.step(&actions[i * ad..(i + 1) * ad], obs)?;
            slot.env.info(info)?;
            self.rewards[j] = out.reward;
            self.terminated[j] = out.terminated;
            self.truncated[j] = out.truncated;
            self.success[j] = out.success;
            if out.terminated || out.truncated {
                match mode {
                    AutoReset::NextStep => slot.pending_reset = true,
                    AutoReset::SameStep => {
                        self.final_obs[j * od..(j + 1) * od].copy_from_slice(obs);
                        self.final_info[j * id..(j + 1) * id].copy_from_slice(info);
                        self.has_final[j] = true;
                        slot.env.reset(None, obs)?;
                        slot.env.info(info)?;
                    }
                    AutoReset::Disabled => {}
                }
            }
        }
        Ok(())
    }
}

impl VecEnv {
    /// `num_envs` instances of `id` with `options`.
    pub fn new(
        id: &str,
        options: &EnvOptions,
        num_envs: usize,
        config: VecEnvConfig,
    ) -> Result<Self> {
        if num_envs == 0 {
            return Err(EnvError::InvalidOptions(
                "num_envs must be at least 1".into(),
            ));
        }
        if config.num_threads > MAX_THREADS {
            // One rule for every door: a count past the limit is refused, never clamped.
            return Err(EnvError::InvalidOptions(format!(
                "num_threads {} is larger than the limit of {MAX_THREADS}",
                config.num_threads
            )));
        }
        if num_envs > 1 << 20 {
            return Err(EnvError::InvalidOptions(format!(
                "num_envs {num_envs} is larger than the limit of {}",
                1 << 20
            )));
        }
        let entry = crate::registry::lookup(id)?;
        let mut slots = Vec::with_capacity(num_envs);
        for _ in 0..num_envs {
            slots.push(Slot {
                env: entry.make(options)?,
                pending_reset: false,
            });
        }
        let spec = slots[0].env.spec().clone();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = if config.num_threads == 0 {
            cores
        } else {
            config.num_threads
        };
        let pool = shared_pool(threads)?;
        let (od, id_) = (spec.obs_dim(), spec.info_keys.len());
        let buf = VecBuffers {
            obs: vec![0.0; num_envs * od],
            rewards: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            success: vec![false; num_envs],
            info: vec![0.0; num_envs * id_],
            final_obs: vec![0.0; num_envs * od],
            final_info: vec![0.0; num_envs * id_],
            has_final: vec![false; num_envs],
            was_reset: vec![false; num_envs],
        };
        Ok(VecEnv {
            slots,
            spec,
            config,
            pool,
            threads,
            buf,
            clock: ModeClock::default(),
            started: false,
        })
    }

    /// The spec shared by every env.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// The autoreset mode.
    pub fn autoreset(&self) -> AutoReset {
        self.config.autoreset
    }

    /// Worker threads of the pool.
    pub fn num_threads(&self) -> usize {
        self.threads
    }

    /// The threads that step this VecEnv, to run a whole rollout loop on.
    pub fn step_pool(&self) -> StepPool {
        StepPool(self.pool.clone())
    }

    /// The outputs of the last reset or step.
    pub fn buffers(&self) -> &VecBuffers {
        &self.buf
    }

    /// Reset every env; env `i` is seeded with `seed + i` (wrapping), or continues its stream
    /// when `seed` is `None`. Fills `buffers().obs` and `info`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        let mask = vec![true; self.slots.len()];
        self.reset_masked(&mask, seed)
    }

    /// Reset the envs where `mask` is true (seeding as [`VecEnv::reset`]); the other rows of
    /// the buffers are left as they were.
    pub fn reset_masked(&mut self, mask: &[bool], seed: Option<u64>) -> Result<()> {
        if mask.len() != self.slots.len() {
            return Err(EnvError::Shape {
                what: "reset mask",
                expected: self.slots.len(),
                got: mask.len(),
            });
        }
        if !self.started && !mask.iter().all(|&m| m) {
            return Err(EnvError::State(
                "the first reset must reset every env".into(),
            ));
        }
        let (od, id) = (self.spec.obs_dim(), self.spec.info_keys.len());
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if !mask[i] {
                continue;
            }
            let obs = &mut self.buf.obs[i * od..(i + 1) * od];
            slot.env
                .reset(seed.map(|s| s.wrapping_add(i as u64)), obs)?;
            slot.env.info(&mut self.buf.info[i * id..(i + 1) * id])?;
            slot.pending_reset = false;
            self.buf.rewards[i] = 0.0;
            self.buf.terminated[i] = false;
            self.buf.truncated[i] = false;
            self.buf.success[i] = false;
            self.buf.has_final[i] = false;
            self.buf.was_reset[i] = true;
        }
        self.started = true;
        Ok(())
    }

    /// Step every env with its row of `actions` (`num_envs × act_dim`). Every action is checked
    /// before any env moves, so a bad batch is rejected whole and changes nothing.
    pub fn step(&mut self, actions: &[f32]) -> Result<&VecBuffers> {
        let n = self.slots.len();
        let (od, ad, id) = (
            self.spec.obs_dim(),
            self.spec.act_dim(),
            self.spec.info_keys.len(),
        );
        if actions.len() != n * ad {
            return Err(EnvError::Shape {
                what: "actions (num_envs × act_dim)",
                expected: n * ad,
                got: actions.len(),
            });
        }
        if !self.started {
            return Err(EnvError::State("step called before reset".into()));
        }
        for (i, slot) in self.slots.iter().enumerate() {
            if slot.pending_reset {
                continue;
            }
            if slot.env.needs_reset() {
                return Err(EnvError::State(format!(
                    "env {i} has ended its episode; autoreset is disabled, so reset it first"
                )));
            }
            self.spec
                .action_space
                .validate_action(&actions[i * ad..(i + 1) * ad])
                .map_err(|e| EnvError::InvalidValue(format!("env {i}: {e}")))?;
        }
        let mode = self.config.autoreset;
        let (serial, timed) = match self.config.serial {
            Some(s) => (s, false),
            None if self.threads < 2 || n < 2 => (true, false),
            None => self.clock.choose(),
        };
        let t0 = Instant::now();
        let whole = Chunk {
            start: 0,
            slots: &mut self.slots,
            obs: &mut self.buf.obs,
            rewards: &mut self.buf.rewards,
            terminated: &mut self.buf.terminated,
            truncated: &mut self.buf.truncated,
            success: &mut self.buf.success,
            info: &mut self.buf.info,
            final_obs: &mut self.buf.final_obs,
            final_info: &mut self.buf.final_info,
            has_final: &mut self.buf.has_final,
            was_reset: &mut self.buf.was_reset,
        };
        if serial {
            let mut whole = whole;
            whole.step(mode, actions, od, ad, id)?;
        } else {
            let per = n.div_ceil(self.threads);
            let first_err: Mutex<Option<(usize, EnvError)>> = Mutex::new(None);
            let record = |chunk: &Chunk<'_>, e: EnvError| {
                if let Ok(mut slot) = first_err.lock()
                    && slot.as_ref().is_none_or(|(i, _)| chunk.start < *i)
                {
                    *slot = Some((chunk.start, e));
                }
            };
            // The caller steps the first chunk itself and the pool the others: one wake-up
            // fewer per step than handing every chunk to the pool, and no thread idles.
            self.pool.in_place_scope(|s| {
                let (mut own, mut rest) = whole.split(per, od, id);
                while !rest.slots.is_empty() {
                    let take = per.min(rest.slots.len());
                    let (mut head, tail) = rest.split(take, od, id);
                    rest = tail;
                    let record = &record;
                    s.spawn(move |_| {
                        if let Err(e) = head.step(mode, actions, od, ad, id) {
                            record(&head, e);
                        }
                    });
                }
                if let Err(e) = own.step(mode, actions, od, ad, id) {
                    record(&own, e);
                }
            });
            if let Some((_, e)) = first_err.into_inner().ok().flatten() {
                return Err(e);
            }
        }
        if timed {
            self.clock.record(serial, t0.elapsed().as_nanos() as f64);
        }
        Ok(&self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(mode: AutoReset, serial: Option<bool>, steps: usize) -> (Vec<f32>, Vec<bool>) {
        run_where(mode, serial, steps, false)
    }

    /// `run`, from the calling thread or (`on_pool`) from one of the VecEnv's own.
    fn run_where(
        mode: AutoReset,
        serial: Option<bool>,
        steps: usize,
        on_pool: bool,
    ) -> (Vec<f32>, Vec<bool>) {
        let opts = EnvOptions {
            horizon: Some(7),
            ..Default::default()
        };
        let cfg = VecEnvConfig {
            autoreset: mode,
            num_threads: 2,
            serial,
        };
        let mut v = VecEnv::new("MPG-Maze2D-v0", &opts, 5, cfg).unwrap();
        v.reset(Some(3)).unwrap();
        let pool = v.step_pool();
        let mut go = || {
            let mut trace = v.buffers().obs.clone();
            let mut flags = vec![];
            for t in 0..steps {
                let a: Vec<f32> = (0..10)
                    .map(|k| ((k * 7 + t) % 5) as f32 / 2.0 - 1.0)
                    .collect();
                let b = v.step(&a).unwrap();
                trace.extend_from_slice(&b.obs);
                trace.extend_from_slice(&b.final_obs);
                flags.extend_from_slice(&b.truncated);
                flags.extend_from_slice(&b.has_final);
                flags.extend_from_slice(&b.was_reset);
            }
            (trace, flags)
        };
        if on_pool { pool.install(go) } else { go() }
    }

    #[test]
    fn stepping_from_the_pools_own_threads_gives_the_same_bits() {
        let (a, fa) = run(AutoReset::NextStep, Some(true), 50);
        for serial in [Some(false), None] {
            let (b, fb) = run_where(AutoReset::NextStep, serial, 50, true);
            assert_eq!(fa, fb);
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    #[test]
    fn serial_and_parallel_are_bit_identical() {
        for mode in [AutoReset::NextStep, AutoReset::SameStep] {
            let (a, fa) = run(mode, Some(true), 20);
            let (b, fb) = run(mode, Some(false), 20);
            assert_eq!(fa, fb);
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    #[test]
    fn the_measured_mode_gives_the_serial_bits() {
        // Long enough for the first parallel burst and a switch of mode or two.
        let (a, fa) = run(AutoReset::NextStep, Some(true), 400);
        let (b, fb) = run(AutoReset::NextStep, None, 400);
        assert_eq!(fa, fb);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn the_clock_takes_the_faster_mode_and_probes_the_other() {
        let mut c = ModeClock::default();
        assert_eq!(c.choose(), (true, true));
        c.record(true, 1000.0);
        // Parallel unmeasured: a burst of it, its first step not timed.
        let burst: Vec<_> = (0..PROBE_BURST).map(|_| c.choose()).collect();
        assert_eq!(burst[0], (false, false));
        assert!(burst[1..].iter().all(|&m| m == (false, true)));
        for _ in 1..PROBE_BURST {
            c.record(false, 3000.0);
        }
        assert_eq!(c.choose(), (true, true));
        // Serial stays, until its batches have cost PROBE_RATIO bursts of parallel.
        let mut steps = 0;
        while c.choose() == (true, true) {
            c.record(true, 1000.0);
            steps += 1;
            assert!(steps < 10_000, "never probed");
        }
        assert!(
            steps as f64 >= PROBE_RATIO * PROBE_BURST as f64 * 3.0 - 1.0,
            "{steps}"
        );
        // A burst that finds parallel faster now switches to it.
        for _ in 1..PROBE_BURST {
            assert!(!c.choose().0);
            c.record(false, 200.0);
        }
        assert_eq!(c.choose(), (false, true));
    }

    #[test]
    fn next_step_resets_after_the_end() {
        let opts = EnvOptions {
            horizon: Some(3),
            ..Default::default()
        };
        let mut v = VecEnv::new(
            "MPG-GridCorners-BottomLeft-v0",
            &opts,
            2,
            VecEnvConfig::default(),
        )
        .unwrap();
        v.reset(Some(0)).unwrap();
        for _ in 0..2 {
            let b = v.step(&[0.0, 0.0]).unwrap();
            assert!(!b.truncated[0]);
        }
        assert!(v.step(&[0.0, 0.0]).unwrap().truncated.iter().all(|&t| t));
        let b = v.step(&[0.0, 0.0]).unwrap();
        assert!(b.was_reset.iter().all(|&r| r));
        assert!(b.rewards.iter().all(|&r| r == 0.0));
    }

    #[test]
    fn bad_batch_changes_nothing() {
        let mut v = VecEnv::new(
            "MPG-Maze2D-v0",
            &EnvOptions::default(),
            3,
            VecEnvConfig::default(),
        )
        .unwrap();
        v.reset(Some(1)).unwrap();
        let before = v.buffers().obs.clone();
        let mut a = vec![0.5; 6];
        a[5] = f32::NAN;
        let e = v.step(&a).err().unwrap();
        assert!(e.to_string().contains("env 2"), "{e}");
        assert_eq!(before, v.buffers().obs);
        assert!(v.step(&[0.0; 5]).is_err());
    }

    #[test]
    fn disabled_mode_requires_a_reset() {
        let opts = EnvOptions {
            horizon: Some(1),
            ..Default::default()
        };
        let cfg = VecEnvConfig {
            autoreset: AutoReset::Disabled,
            ..Default::default()
        };
        let mut v = VecEnv::new("MPG-GridCorners-TopRight-v0", &opts, 2, cfg).unwrap();
        v.reset(Some(0)).unwrap();
        v.step(&[1.0, 1.0]).unwrap();
        assert!(v.step(&[1.0, 1.0]).is_err());
        v.reset_masked(&[true, true], None).unwrap();
        v.step(&[1.0, 1.0]).unwrap();
    }

    #[test]
    fn thread_counts_past_the_limit_are_refused() {
        let o = EnvOptions::default();
        let cfg = |num_threads| VecEnvConfig {
            num_threads,
            ..Default::default()
        };
        let id = "MPG-GridCorners-TopLeft-v0";
        assert!(VecEnv::new(id, &o, 2, cfg(2)).is_ok());
        for bad in [MAX_THREADS + 1, usize::MAX] {
            let e = VecEnv::new(id, &o, 2, cfg(bad)).err().unwrap();
            assert!(matches!(e, EnvError::InvalidOptions(_)), "{e}");
        }
    }
}
