//! Token-by-token decoding of an action chunk: the paper's setting, an
//! autoregressive policy that proposes `k` action tokens at once, each
//! conditioned on the tokens before it.
//!
//! For token `j` of a chunk decoded at the executed state `x_t`, the shield
//! scores every action from the state *predicted* after tokens `1..j-1`,
//! `x̂_{t+j-1} = f(.. f(x_t, a_1) .., a_{j-1})`: the candidate prefix is
//! `x_0..x_t, x̂_{t+1}..x̂_{t+j-1}, f(x̂_{t+j-1}, a)` (the paper's equation for
//! step `t + k`). The token is masked (HCD), reweighted (RCD) or filtered by
//! the shield's own strategy, drawn (seeded) and handed back to the policy
//! before it proposes token `j + 1`.
//!
//! Token 1 is decided by the shield itself at the executed state, so a
//! caller that then executes it (`Shield::act`) counts it as decided; tokens
//! `2..k` are decided by a copy of the shield into which the predicted states
//! are committed as if executed (its monitor, visit counts and margins
//! follow the plan; the copy is dropped). Predictions come from a
//! [`Dynamics`] (the shield's unicycle unless one is handed in), never from
//! the caller.
//!
//! [`ChunkDecoder`] adds the re-plan rule: decode `chunk` tokens, execute the
//! first `execute` of them, then decode again from the executed state. A
//! planned token the shield replaced at execution (the real state differed
//! from the prediction) ends the plan early: the rest was planned from a
//! state that was not reached.

use std::collections::VecDeque;

use super::{sample_rng, SampleRng, Selection};
use crate::error::{Error, Result};
use crate::model::Dynamics;
use crate::shield::{Shield, Step};

/// A sequence model that proposes action tokens one at a time.
pub trait TokenPolicy {
    /// The logits `(A,)` of the next token given the chunk's tokens decoded so
    /// far (`tokens` is empty for the chunk's first token). The policy's own
    /// context (the episode's observations and executed actions) is its own.
    fn next_token_logits(&mut self, tokens: &[usize], logits: &mut [f64]) -> Result<()>;
}

/// One decoded token of a chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkToken {
    /// The shield's decision: `action` is the decoded token, `agent_action`
    /// what the policy's own draw would have been.
    pub step: Step,
    /// The state the token was scored from: `x_t` for the first, then the
    /// predicted `x̂_{t+j-1}`.
    pub state: Vec<f64>,
    /// Each action's robustness from that state.
    pub robustness: Vec<f64>,
    /// The policy's logits for this token.
    pub logits: Vec<f64>,
}

/// One token of a chunk as the Python layer publishes it (a batch of these
/// stacks into the chunk's columns).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct TokenRecord<'a> {
    #[serde(rename = "tokens")]
    pub token: usize,
    #[serde(rename = "agent_tokens")]
    pub agent_token: usize,
    pub intervened: bool,
    pub dead_end: bool,
    #[serde(rename = "states")]
    pub state: &'a [f64],
    pub robustness: &'a [f64],
    pub probs: &'a [f64],
    pub logits: &'a [f64],
}

impl ChunkToken {
    pub fn record(&self) -> TokenRecord<'_> {
        TokenRecord {
            token: self.step.action,
            agent_token: self.step.agent_action,
            intervened: self.step.intervened,
            dead_end: self.step.dead_end,
            state: &self.state,
            robustness: &self.robustness,
            probs: &self.step.probs,
            logits: &self.logits,
        }
    }
}

/// Decode a chunk of `k` tokens at the state `state` the shield was just
/// scored at (see the module docs). `model`: the dynamics that predict the
/// states between tokens (default: the shield's unicycle). `rng`: `None`
/// decodes greedily.
pub fn decode_chunk(
    shield: &mut Shield,
    model: Option<&dyn Dynamics>,
    policy: &mut dyn TokenPolicy,
    state: &[f64],
    k: usize,
    mut rng: Option<&mut SampleRng>,
) -> Result<Vec<ChunkToken>> {
    if k == 0 {
        return Err(Error::InvalidArgument("a chunk has at least one token (chunk >= 1)".into()));
    }
    if !shield.is_scored() {
        return Err(Error::InvalidArgument(
            "the shield has no scores for the current state: observe the executed state before decoding a chunk".into(),
        ));
    }
    let own;
    let model: &dyn Dynamics = match (model, shield.unicycle()) {
        (Some(m), _) => m,
        (None, Some(u)) => {
            own = u.clone();
            &own
        }
        (None, None) => {
            return Err(Error::InvalidArgument(
                "this shield has no unicycle: pass the dynamics (model=) that predicts the states between a chunk's tokens".into(),
            ))
        }
    };
    let (na, n) = (shield.n_actions(), model.state_dim());
    if model.n_actions() != na || state.len() != n {
        return Err(Error::Shape(format!(
            "the dynamics has {} actions and {n}-component states; the shield has {na} actions and the state {} components",
            model.n_actions(),
            state.len()
        )));
    }
    let mut tokens = Vec::with_capacity(k);
    let mut decoded = Vec::with_capacity(k);
    let mut logits = vec![0.0; na];
    let mut successors = vec![0.0; na * n];
    let mut at = state.to_vec();
    let mut plan: Option<Shield> = None;
    for j in 0..k {
        policy.next_token_logits(&tokens, &mut logits)?;
        let selection = match rng.as_deref_mut() {
            Some(r) => Selection::Sample(r),
            None => Selection::Greedy,
        };
        let step = match &mut plan {
            None => shield.decide(&logits, selection)?,
            Some(p) => p.decide(&logits, selection)?,
        };
        let robustness = plan.as_ref().unwrap_or(shield).scores().robustness.clone();
        let token = step.action;
        decoded.push(ChunkToken { step, state: at.clone(), robustness, logits: logits.clone() });
        tokens.push(token);
        if j + 1 == k {
            break;
        }
        let p = plan.get_or_insert_with(|| shield.clone());
        p.act(token)?;
        model.predict(&at, &mut successors)?;
        at.copy_from_slice(&successors[token * n..(token + 1) * n]);
        p.observe_with(model, &at)?;
    }
    Ok(decoded)
}

/// The re-plan rule over [`decode_chunk`]: decode `chunk` tokens, execute the
/// first `execute` of them (all by default), then decode again.
#[derive(Debug, Clone)]
pub struct ChunkDecoder {
    chunk: usize,
    execute: usize,
    seed: Option<u64>,
    rng: Option<SampleRng>,
    planned: VecDeque<usize>,
    /// The token handed out by the last [`next_action`](Self::next_action).
    pending: Option<usize>,
    last: Vec<ChunkToken>,
    replanned: bool,
    chunks: u64,
}

impl ChunkDecoder {
    /// `execute` in `1..=chunk` (`None` = `chunk`); `seed`: sample with a
    /// [`SampleRng`] seeded so (`None` = greedy).
    pub fn new(chunk: usize, execute: Option<usize>, seed: Option<u64>) -> Result<ChunkDecoder> {
        let execute = execute.unwrap_or(chunk);
        if chunk == 0 || execute == 0 || execute > chunk {
            return Err(Error::InvalidArgument(format!(
                "chunk = {chunk}, execute = {execute}: a chunk has at least one token and execute is in 1..=chunk \
                 (how many of its tokens run before the next chunk is decoded)"
            )));
        }
        Ok(ChunkDecoder {
            chunk,
            execute,
            seed,
            rng: seed.map(sample_rng),
            planned: VecDeque::new(),
            pending: None,
            last: Vec::new(),
            replanned: false,
            chunks: 0,
        })
    }

    pub fn chunk(&self) -> usize {
        self.chunk
    }
    pub fn execute(&self) -> usize {
        self.execute
    }
    pub fn seed(&self) -> Option<u64> {
        self.seed
    }
    /// The last chunk decoded.
    pub fn last_chunk(&self) -> &[ChunkToken] {
        &self.last
    }
    /// Whether the last [`next_action`](Self::next_action) decoded a new chunk.
    pub fn replanned(&self) -> bool {
        self.replanned
    }
    /// Chunks decoded since the last reset.
    pub fn chunks(&self) -> u64 {
        self.chunks
    }
    /// The tokens still planned after the pending one.
    pub fn planned(&self) -> Vec<usize> {
        self.planned.iter().copied().collect()
    }

    /// Drop the plan (a new episode); with `seed`, reseed the generator.
    pub fn reset(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.seed = Some(s);
            self.rng = Some(sample_rng(s));
        }
        self.planned.clear();
        self.pending = None;
        self.last.clear();
        self.replanned = false;
        self.chunks = 0;
    }

    /// The next action to execute at `state` (the state the shield was just
    /// scored at): the plan's next token, or the first of a freshly decoded chunk.
    pub fn next_action(&mut self, shield: &mut Shield, model: Option<&dyn Dynamics>, policy: &mut dyn TokenPolicy, state: &[f64]) -> Result<usize> {
        self.replanned = self.planned.is_empty();
        if self.replanned {
            self.last = decode_chunk(shield, model, policy, state, self.chunk, self.rng.as_mut())?;
            self.planned.extend(self.last.iter().take(self.execute).map(|t| t.step.action));
            self.chunks += 1;
        }
        let token = self.planned.pop_front().expect("a decoded chunk has a token");
        self.pending = Some(token);
        Ok(token)
    }

    /// The action actually executed for the last token handed out: when the
    /// shield replaced it, the rest of the plan is dropped.
    pub fn executed(&mut self, action: usize) {
        if self.pending.take().is_some_and(|p| p != action) {
            self.planned.clear();
        }
    }
}
