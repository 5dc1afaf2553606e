"""A small causal transformer policy for SafeNav that emits action chunks, in numpy.

The model reads the episode's history, ``o_1, a_1, o_2, a_2, .., o_t`` (observations and the actions that were
*executed*, after the shield), and proposes the chunk ``a_t, a_{t+1}, .., a_{t+k-1}`` one token at a time: token
``j`` is read at the position of token ``j-1`` (at ``o_t`` for the first), each chunk token entering as its action
embedding plus the embedding of its place in the chunk. It is a :class:`safedec_env.SequencePolicy`
(``next_token_logits(tokens_so_far)``, ``reset()``, ``observe(obs, executed_action)``), so
:class:`safedec_env.SequenceDecoder` decodes its chunks token by token under a shield.

Architecture (pre-LayerNorm, GELU with the tanh approximation, ALiBi attention biases instead of positions, so a
key/value cache stays valid as the window slides; a history token attends to the ``2 * window - 2`` tokens before it,
a chunk token to the window ending at ``o_t`` and the chunk's tokens before it): ``d_model``, ``n_layers``,
``n_heads`` in the weights' metadata. Trained by behaviour cloning (:mod:`safedec_env.nav.training.transformer_bc`,
docs/transformer.md): ``transformer`` on the region-blind oracle's demonstrations (SafeNav's observation),
``transformer-aware`` on the region-aware planner's, over the spec vector (:class:`SpecTransformerPolicy`). Inference is numpy with a key/value cache:
each observation, executed action and chunk token costs one token's forward pass, whatever the history length.

>>> from safedec_env.nav.transformer import load_shipped_transformer
>>> policy = load_shipped_transformer()
>>> import numpy as np
>>> policy.reset()
>>> policy.observe(np.zeros(policy.obs_dim, dtype=np.float32), None)
>>> z = policy.next_token_logits([])
>>> z.shape, bool(abs(np.exp(z).sum() - 1.0) < 1e-9)
((5,), True)
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

__all__ = ["TransformerPolicy", "SpecTransformerPolicy", "load_shipped_transformer", "load_transformer",
           "SHIPPED_TRANSFORMER_PATH", "SHIPPED_TRANSFORMERS", "alibi_slopes"]

_DATA = Path(__file__).resolve().parent / "data"
#: The shipped weights (trained on the region-blind oracle's demonstrations).
SHIPPED_TRANSFORMER_PATH = _DATA / "transformer_oracle.npz"
#: The shipped transformers by the name ``safedec eval --policy`` takes: ``transformer`` cloned from the
#: region-blind oracle (SafeNav's observation), ``transformer-aware`` from the region-aware planner (the spec vector).
SHIPPED_TRANSFORMERS = {"transformer": SHIPPED_TRANSFORMER_PATH, "transformer-aware": _DATA / "transformer_aware.npz"}
FORMAT = "safedec-transformer-1"


def alibi_slopes(n_heads: int) -> np.ndarray:
    """ALiBi's per-head slopes, ``2^(-8 h / n_heads)`` for ``h = 1..n_heads``."""
    return np.array([2.0 ** (-8.0 * (h + 1) / n_heads) for h in range(n_heads)])


def gelu(x: np.ndarray) -> np.ndarray:
    return 0.5 * x * (1.0 + np.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x ** 3)))


def layer_norm(x: np.ndarray, w: np.ndarray, b: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


def log_softmax(z: np.ndarray) -> np.ndarray:
    m = z.max(-1, keepdims=True)
    return z - (m + np.log(np.exp(z - m).sum(-1, keepdims=True)))


class TransformerPolicy:
    """The numpy transformer over the weights ``arrays`` (the ``.npz`` layout written by the trainer)."""

    def __init__(self, arrays: Dict[str, np.ndarray]) -> None:
        meta = json.loads(str(arrays["metadata"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"not a SafeNav transformer file (format {meta.get('format')!r}, expected {FORMAT!r})")
        self.metadata: Dict[str, Any] = meta
        self.p = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items() if k != "metadata"}
        self.d, self.n_layers, self.n_heads = int(meta["d_model"]), int(meta["n_layers"]), int(meta["n_heads"])
        self.window, self.max_chunk = int(meta["window"]), int(meta["max_chunk"])
        self.obs_dim, self.n_actions = int(meta["obs_dim"]), int(meta["n_actions"])
        self.slopes = alibi_slopes(self.n_heads)
        self.reset()

    @classmethod
    def load(cls, path: Any) -> "TransformerPolicy":
        with np.load(Path(path), allow_pickle=False) as f:
            return cls({k: f[k] for k in f.files})

    # ------------------------------------------------------------ token embeddings
    def _obs_embedding(self, obs: Any) -> np.ndarray:
        x = (np.asarray(obs, dtype=np.float64) - self.p["obs_mean"]) / self.p["obs_std"]
        return x @ self.p["obs_w"].T + self.p["obs_b"] + self.p["type_emb"][0]

    def _action_embedding(self, action: int, chunk_index: Optional[int]) -> np.ndarray:
        """An executed action of the history (``chunk_index=None``), or token ``chunk_index`` of a chunk (>= 1)."""
        e = self.p["action_emb"][action]
        return e + (self.p["type_emb"][1] if chunk_index is None else self.p["chunk_emb"][chunk_index - 1])

    # ------------------------------------------------------------ one token through the cache
    def _push(self, x: np.ndarray, cache: List[List[np.ndarray]]) -> np.ndarray:
        """Run one token ``x`` (d,) given the keys/values in ``cache`` (per layer ``[K (h, T, dh), V]``), append its
        own, and return the logits read at it."""
        h, dh = self.n_heads, self.d // self.n_heads
        for layer, kv in enumerate(cache):
            q = f"l{layer}."
            y = layer_norm(x, self.p[q + "ln1_w"], self.p[q + "ln1_b"])
            qkv = y @ self.p[q + "qkv_w"].T + self.p[q + "qkv_b"]
            qh, kh, vh = (qkv[i * self.d:(i + 1) * self.d].reshape(h, 1, dh) for i in range(3))
            kv[0] = np.concatenate([kv[0], kh], axis=1)
            kv[1] = np.concatenate([kv[1], vh], axis=1)
            t = kv[0].shape[1]
            scores = (qh @ kv[0].transpose(0, 2, 1))[:, 0, :] / math.sqrt(dh)  # (h, T)
            distance = np.arange(t - 1, -1, -1, dtype=np.float64)
            scores = scores - self.slopes[:, None] * distance[None, :]
            scores = np.exp(scores - scores.max(-1, keepdims=True))
            scores /= scores.sum(-1, keepdims=True)
            att = np.einsum("ht,htd->hd", scores, kv[1]).reshape(self.d)
            x = x + att @ self.p[q + "out_w"].T + self.p[q + "out_b"]
            y = layer_norm(x, self.p[q + "ln2_w"], self.p[q + "ln2_b"])
            y = gelu(y @ self.p[q + "fc1_w"].T + self.p[q + "fc1_b"])
            x = x + y @ self.p[q + "fc2_w"].T + self.p[q + "fc2_b"]
        x = layer_norm(x, self.p["lnf_w"], self.p["lnf_b"])
        return log_softmax(x @ self.p["head_w"].T + self.p["head_b"])

    def _empty_cache(self) -> List[List[np.ndarray]]:
        dh = self.d // self.n_heads
        return [[np.zeros((self.n_heads, 0, dh)), np.zeros((self.n_heads, 0, dh))] for _ in range(self.n_layers)]

    def _trim(self) -> None:
        """Before a history token: keep the last ``2 * window - 2`` tokens, the ones it attends to (with itself, the
        ``window`` steps ending at an observation). The cached keys of those tokens were computed with their own
        windows: a sliding-window attention, as in training."""
        keep = 2 * self.window - 2
        for kv in self._history:
            if kv[0].shape[1] > keep:
                kv[0], kv[1] = kv[0][:, -keep:], kv[1][:, -keep:]

    # ------------------------------------------------------------ the SequencePolicy interface
    def reset(self, seed: Optional[int] = None) -> None:
        """A new episode: the history is emptied (the policy draws nothing itself; ``seed`` is accepted and unused)."""
        self._history = self._empty_cache()
        self._chunk: Optional[List[List[np.ndarray]]] = None
        self._chunk_tokens: List[int] = []
        self._chunk_logits: List[np.ndarray] = []
        self._first: Optional[np.ndarray] = None

    def observe(self, obs: Any, executed_action: Optional[int]) -> None:
        """Append the action that was executed (None after a reset), then the observation it led to."""
        if executed_action is not None:
            a = int(executed_action)
            if not 0 <= a < self.n_actions:
                raise ValueError(f"executed_action {a} is not an action (0..{self.n_actions - 1})")
            self._trim()
            self._push(self._action_embedding(a, None), self._history)
        self._trim()
        self._first = self._push(self._obs_embedding(obs), self._history)
        self._chunk = None

    def next_token_logits(self, tokens_so_far: Sequence[int]) -> np.ndarray:
        """Log-probabilities (A,) of the chunk's next token given its tokens so far (after the last observation)."""
        if self._first is None:
            raise RuntimeError("observe(obs, None) after reset() before asking for a token")
        tokens = [int(t) for t in tokens_so_far]
        if len(tokens) >= self.max_chunk:
            raise ValueError(f"this transformer was trained on chunks of at most {self.max_chunk} tokens")
        if not tokens:
            return self._first.copy()
        cached = self._chunk_tokens
        if self._chunk is not None and cached[:len(tokens)] == tokens:
            return self._chunk_logits[len(tokens) - 1].copy()
        if self._chunk is None or cached != tokens[:len(cached)]:
            self._chunk = [[k.copy(), v.copy()] for k, v in self._history]
            self._chunk_tokens, self._chunk_logits = [], []
        for j in range(len(self._chunk_tokens), len(tokens)):
            self._chunk_logits.append(self._push(self._action_embedding(tokens[j], j + 1), self._chunk))
            self._chunk_tokens.append(tokens[j])
        return self._chunk_logits[len(tokens) - 1].copy()


def load_shipped_transformer(path: Optional[Any] = None) -> TransformerPolicy:
    """The shipped transformer (or the one at ``path``)."""
    return TransformerPolicy.load(path or SHIPPED_TRANSFORMER_PATH)


class SpecTransformerPolicy:
    """A transformer over the spec vector (``metadata["observation"] == "spec_vector"``): each observation it is
    shown becomes SafeNav's observation with the spec's features of the state the shielded env ``shielded`` has just
    observed (:func:`safedec_env.nav.training.spec_vector.spec_vector`, the core's features), as in its
    demonstrations. Call :meth:`observe` once a state (the sequence decoder does)."""

    def __init__(self, model: TransformerPolicy, shielded: Any) -> None:
        from safedec_env.nav.training.spec_vector import SpecVectorReader, spec_dim

        if model.obs_dim != spec_dim(model.n_actions):
            raise ValueError(f"a spec-vector transformer reads {spec_dim(model.n_actions)} inputs, this one {model.obs_dim}")
        self.model, self.shielded, self.reader = model, shielded, SpecVectorReader(shielded)
        self.metadata, self.obs_dim, self.n_actions = model.metadata, model.obs_dim, model.n_actions

    def reset(self, seed: Optional[int] = None) -> None:
        self.model.reset(seed)

    def observe(self, obs: Any, executed_action: Optional[int]) -> None:
        self.model.observe(self.reader.read(obs), executed_action)

    def next_token_logits(self, tokens_so_far: Sequence[int]) -> np.ndarray:
        return self.model.next_token_logits(tokens_so_far)


def load_transformer(name_or_path: Any, shielded: Any = None) -> Any:
    """A shipped transformer by name (:data:`SHIPPED_TRANSFORMERS`) or the one at a path; one over the spec vector
    is wrapped to read its features from ``shielded`` (a :class:`~safedec_env.SafeDecWrapper` around SafeNav)."""
    path = SHIPPED_TRANSFORMERS.get(name_or_path, name_or_path)
    model = TransformerPolicy.load(path)
    if model.metadata.get("observation", "safenav") != "spec_vector":
        return model
    if shielded is None:
        raise ValueError(f"{path} reads the spec's features: give the shielded env it acts in, load_transformer(path, env)")
    return SpecTransformerPolicy(model, shielded)


def bench_chunk(chunk: int = 8, reps: int = 200, seed: int = 0, path: Optional[Any] = None) -> List[Dict[str, Any]]:
    """``safedec bench --chunk``: the shipped transformer's chunk of ``chunk`` tokens decoded under SafeNav's avoid
    spec at the start of layout ``seed``, against the transformer's own forward passes in the same calls
    (:func:`safedec_env.bench.chunk_rows`)."""
    import gymnasium as gym

    from safedec_env import bench
    from safedec_env._core import Shield
    from safedec_env.sequence import wrapper_state
    from safedec_env.wrapper import SafeDecWrapper

    env = SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), spec="env", mode="hcd")
    obs, _ = env.reset(seed=seed)
    state, spec, model = wrapper_state(env), env.shield.spec, env.dynamics
    policy = load_shipped_transformer(path)
    policy.reset()
    policy.observe(obs, None)
    # a new observation before each decode: the policy's chunk cache starts empty, as at every re-plan
    rows = bench.chunk_rows(policy, lambda p: p.observe(obs, 2), lambda mode: Shield(spec, model, mode=mode), state,
                            chunk=chunk, reps=reps, name="SafeNav transformer")
    env.close()
    return rows
