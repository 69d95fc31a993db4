//! The reward networks on candle: the demo-conditioned discriminator `d(τ, s, a)` (or
//! GAIL's plain `D(s, a)`) and the proximity `p(s)`. Test-only: the reference the
//! hand-written passes and the scoring path are held to (the model's weights are
//! [`crate::params::Params`]).

use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;

use crate::config::ProxHead;
use crate::error::Result;
use crate::nn::{Linear, Lstm, LstmConfig, Mlp, MlpConfig, ParamStore};

/// Shape of a discriminator.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscConfig {
    /// Encoded (s, a) width.
    pub sa_in: usize,
    /// MLP width (256).
    pub hidden: usize,
    /// Demo encoder: `Some` for the demo-conditioned discriminator, `None` for GAIL's.
    pub lstm: Option<LstmConfig>,
}

/// `d(τ, s, a)`: an LSTM over the demo's (s, a) sequence, a tanh MLP over (s, a), their
/// concatenation through `FC(hidden) → tanh → FC(1)`; a logit (sigmoid gives `d`).
#[derive(Debug, Clone)]
pub struct Discriminator {
    /// Demo encoder (`None` for GAIL).
    pub encoder: Option<Lstm>,
    /// (s, a) encoder: `sa_in → hidden → hidden`, tanh after both.
    pub sa: Mlp,
    /// First head layer over `[demo embedding, sa embedding]` (demo part first).
    pub head1: Linear,
    /// Output layer `hidden → 1`.
    pub head2: Linear,
}

impl Discriminator {
    /// Parameters named `disc.*`.
    pub fn init(c: &DiscConfig, store: &mut ParamStore, rng: &mut ChaCha8Rng) -> Result<Self> {
        let encoder = match &c.lstm {
            Some(l) => Some(Lstm::init(l, store, "disc.lstm", rng)?),
            None => None,
        };
        let emb = c.lstm.as_ref().map_or(0, |l| l.hidden);
        let sa = Mlp::init(
            &MlpConfig {
                input: c.sa_in,
                hidden: vec![c.hidden, c.hidden],
                output: None,
            },
            store,
            "disc.sa",
            rng,
        )?;
        let head1 = Linear::init(emb + c.hidden, c.hidden, store, "disc.head1", rng)?;
        let head2 = Linear::init(c.hidden, 1, store, "disc.head2", rng)?;
        Ok(Discriminator {
            encoder,
            sa,
            head1,
            head2,
        })
    }

    /// Demo embeddings: `(K, demo_len, sa_in) → (K, emb)`; `None` without an encoder.
    pub fn encode(&self, demos: &Tensor) -> Result<Option<Tensor>> {
        match &self.encoder {
            Some(e) => Ok(Some(e.forward(demos)?)),
            None => Ok(None),
        }
    }

    /// Logits `(n)` for rows `sa: (n, sa_in)`, each conditioned on the embedding row
    /// `demo_idx[i]` of `emb: (K, emb)` (ignored without an encoder). One demo encoding serves
    /// every row that points at it.
    pub fn logits(&self, emb: Option<&Tensor>, demo_idx: &Tensor, sa: &Tensor) -> Result<Tensor> {
        let h = self.sa.forward(sa)?;
        let x = match emb {
            Some(e) => Tensor::cat(&[&e.index_select(demo_idx, 0)?, &h], 1)?,
            None => h,
        };
        let z = self.head2.forward(&self.head1.forward(&x)?.tanh()?)?;
        Ok(z.squeeze(1)?)
    }
}

/// `p(s)`: a tanh MLP `obs → hidden → hidden → 1` with a sigmoid (or clamped, see
/// [`ProxHead`]) output.
#[derive(Debug, Clone)]
pub struct Proximity {
    /// The MLP up to the logit.
    pub mlp: Mlp,
    /// How the MLP's output is bounded to `[0, 1]`.
    pub head: ProxHead,
}

impl Proximity {
    /// Parameters named `{prefix}.*`.
    pub fn init(
        obs_in: usize,
        hidden: usize,
        store: &mut ParamStore,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let mlp = Mlp::init(
            &MlpConfig {
                input: obs_in,
                hidden: vec![hidden, hidden],
                output: Some(1),
            },
            store,
            prefix,
            rng,
        )?;
        Ok(Proximity {
            mlp,
            head: ProxHead::Sigmoid,
        })
    }

    /// The same network with another output bound.
    pub fn with_head(mut self, head: ProxHead) -> Self {
        self.head = head;
        self
    }

    /// `(n, obs) → (n)` proximities in `[0, 1]`.
    pub fn forward(&self, s: &Tensor) -> Result<Tensor> {
        let z = self.mlp.forward(s)?;
        let p = match self.head {
            ProxHead::Sigmoid => candle_nn::ops::sigmoid(&z)?,
            ProxHead::Clamp => z.clamp(0.0f32, 1.0f32)?,
        };
        Ok(p.squeeze(1)?)
    }
}
