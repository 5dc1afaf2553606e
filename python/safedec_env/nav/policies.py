"""Learned base policies for SafeNav that run in numpy (no torch needed).

The package ships a PPO policy trained on ``SafeNav-v0`` without specs
(``examples/train_ppo.py``, docs/design/ppo.md) as a small ``.npz`` file:
``python/safedec_env/nav/data/ppo_safenav.npz``. :class:`NumpyPolicy` runs its
forward pass (observation normalisation, the policy MLP and the action head)
in numpy and gives the same logits as the stable-baselines3 policy.

The interface matches :class:`safedec_env.nav.envs.oracle.OraclePolicy`, so the two
base policies are interchangeable in an evaluation loop:

- ``logits(obs)``: float64 logits over the actions, shape ``(A,)`` (or
  ``(N, A)`` for a batch). They are normalised log-probabilities
  (``log_softmax`` of the action head), exactly what SB3's
  ``policy.get_distribution(obs).distribution.logits`` returns; any decoding
  that takes a softmax treats them like the raw head output.
- ``act(obs, deterministic=True)``: the argmax, or a sample from
  ``softmax(logits)`` with the policy's own generator.
- ``reset(seed=None)``: reseeds that generator (the policy has no memory).

>>> from safedec_env.nav.policies import load_shipped_policy
>>> policy = load_shipped_policy()
>>> policy.obs_dim, policy.n_actions
(42, 5)
>>> import numpy as np
>>> z = policy.logits(np.zeros(policy.obs_dim, dtype=np.float32))
>>> z.shape, z.dtype, bool(abs(np.exp(z).sum() - 1.0) < 1e-9)
((5,), dtype('float64'), True)

Export another SB3 model (needs torch; PPO, MaskablePPO or any
``ActorCriticPolicy`` subclass with the default flatten feature extractor)
with :func:`export_sb3_policy`, or load a zip directly with
:func:`load_policy` (which exports in memory).
"""

from __future__ import annotations

import io
import json
import os
import pickle
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Sequence, Union

import numpy as np

from safedec_env._core import softmax

__all__ = [
    "NumpyPolicy",
    "PolicyFileError",
    "load_shipped_policy",
    "load_policy",
    "export_sb3_policy",
    "sb3_policy_arrays",
    "find_vecnormalize",
    "rollout",
    "SHIPPED_POLICY_PATH",
    "FORMAT_VERSION",
]

#: Where the shipped PPO policy lives inside the package.
SHIPPED_POLICY_PATH = Path(__file__).resolve().parent / "data" / "ppo_safenav.npz"

#: Version of the ``.npz`` layout written by :func:`export_sb3_policy`.
FORMAT_VERSION = 1

PathLike = Union[str, "os.PathLike[str]"]

_ACTIVATIONS: Dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "leaky_relu": lambda x: np.where(x > 0, x, 0.01 * x),
    "silu": lambda x: x / (1.0 + np.exp(-x)),
    "identity": lambda x: x,
}
# torch.nn class name -> our activation name
_TORCH_ACTIVATIONS: Dict[str, str] = {
    "Tanh": "tanh",
    "ReLU": "relu",
    "ELU": "elu",
    "LeakyReLU": "leaky_relu",
    "SiLU": "silu",
    "Identity": "identity",
}


class PolicyFileError(ValueError):
    """A policy file is missing, unreadable or not in the expected layout."""


def _log_softmax(z: np.ndarray) -> np.ndarray:
    m = np.max(z, axis=-1, keepdims=True)
    return z - (m + np.log(np.sum(np.exp(z - m), axis=-1, keepdims=True)))


class NumpyPolicy:
    """An MLP categorical policy (SB3 ``ActorCriticPolicy`` actor) evaluated in numpy.

    Parameters are the arrays of the ``.npz`` layout (see :func:`sb3_policy_arrays`):
    ``weights``/``biases`` of the hidden layers and the action head (the last
    pair), ``activation`` (name), optional observation normalisation
    (``obs_mean``, ``obs_var``, ``obs_epsilon``, ``obs_clip``; SB3's
    ``VecNormalize``: ``clip((obs - mean) / sqrt(var + eps), -clip, clip)``,
    cast to float32 as SB3 does), and ``metadata`` (a JSON-able dict).
    Use :meth:`load` / :func:`load_shipped_policy` rather than this constructor.
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        activation: str = "tanh",
        obs_mean: Optional[np.ndarray] = None,
        obs_var: Optional[np.ndarray] = None,
        obs_epsilon: float = 1e-8,
        obs_clip: float = 10.0,
        metadata: Optional[Dict[str, Any]] = None,
        seed: Optional[int] = None,
    ) -> None:
        if activation not in _ACTIVATIONS:
            raise PolicyFileError(f"unknown activation {activation!r}; allowed: {', '.join(_ACTIVATIONS)}")
        if len(weights) != len(biases) or not weights:
            raise PolicyFileError("need as many weight matrices as bias vectors, at least one (the action head)")
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        prev = self.weights[0].shape[1] if self.weights[0].ndim == 2 else -1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if w.ndim != 2 or b.shape != (w.shape[0],) or w.shape[1] != prev:
                raise PolicyFileError(
                    f"layer {i}: weight {w.shape} / bias {b.shape} do not chain (expected input width {prev})"
                )
            prev = w.shape[0]
        self.obs_dim = int(self.weights[0].shape[1])
        self.n_actions = int(self.weights[-1].shape[0])
        self.activation = activation
        self._act = _ACTIVATIONS[activation]
        if (obs_mean is None) != (obs_var is None):
            raise PolicyFileError("obs_mean and obs_var must be given together")
        if obs_mean is not None:
            obs_mean = np.asarray(obs_mean, dtype=np.float64)
            obs_var = np.asarray(obs_var, dtype=np.float64)
            if obs_mean.shape != (self.obs_dim,) or obs_var.shape != (self.obs_dim,):
                raise PolicyFileError(
                    f"obs_mean/obs_var must have shape ({self.obs_dim},), got {obs_mean.shape} / {obs_var.shape}"
                )
            self._obs_scale = np.sqrt(obs_var + float(obs_epsilon))
        self.obs_mean = obs_mean
        self.obs_var = obs_var
        self.obs_epsilon = float(obs_epsilon)
        self.obs_clip = float(obs_clip)
        self.metadata: Dict[str, Any] = dict(metadata or {})
        self.rng = np.random.default_rng(seed)

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: PathLike, seed: Optional[int] = None) -> "NumpyPolicy":
        """Load a policy ``.npz`` written by :func:`export_sb3_policy`."""
        path = Path(path)
        if not path.is_file():
            raise PolicyFileError(f"policy file not found: {str(path)!r}")
        try:
            with np.load(path, allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
            raise PolicyFileError(f"{str(path)!r} is not a readable policy .npz file ({exc})") from exc
        return cls.from_arrays(arrays, seed=seed, source=str(path))

    def to_arrays(self) -> Dict[str, np.ndarray]:
        """The ``.npz`` layout of this policy (:meth:`from_arrays` reads it back)."""
        arrays: Dict[str, np.ndarray] = {f"w{i}": w.astype(np.float32) for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b.astype(np.float32) for i, b in enumerate(self.biases)})
        arrays.update(n_layers=np.array(len(self.weights)), obs_mean=self.obs_mean, obs_var=self.obs_var)
        meta = {**self.metadata, "format_version": FORMAT_VERSION, "activation": self.activation,
                "obs_dim": self.obs_dim, "n_actions": self.n_actions, "obs_epsilon": self.obs_epsilon,
                "obs_clip": self.obs_clip}
        arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True, default=str))
        return arrays

    @classmethod
    def from_arrays(
        cls, arrays: Dict[str, np.ndarray], seed: Optional[int] = None, source: str = "<arrays>"
    ) -> "NumpyPolicy":
        """Build a policy from the ``.npz`` layout (a dict of arrays)."""
        if "metadata" not in arrays or "n_layers" not in arrays:
            raise PolicyFileError(
                f"{source!r} is not a safedec policy file (missing 'metadata' / 'n_layers'; "
                f"keys: {sorted(arrays)})"
            )
        try:
            meta = json.loads(str(arrays["metadata"]))
        except ValueError as exc:
            raise PolicyFileError(f"{source!r}: metadata is not valid JSON ({exc})") from exc
        version = meta.get("format_version")
        if version != FORMAT_VERSION:
            raise PolicyFileError(f"{source!r}: unsupported format_version {version!r} (expected {FORMAT_VERSION})")
        n = int(arrays["n_layers"])
        try:
            weights = [arrays[f"w{i}"] for i in range(n)]
            biases = [arrays[f"b{i}"] for i in range(n)]
        except KeyError as exc:
            raise PolicyFileError(f"{source!r}: missing layer array {exc}") from None
        has_norm = "obs_mean" in arrays
        policy = cls(
            weights,
            biases,
            activation=str(meta.get("activation", "tanh")),
            obs_mean=arrays["obs_mean"] if has_norm else None,
            obs_var=arrays["obs_var"] if has_norm else None,
            obs_epsilon=float(meta.get("obs_epsilon", 1e-8)),
            obs_clip=float(meta.get("obs_clip", 10.0)),
            metadata=meta,
            seed=seed,
        )
        for key, want in (("obs_dim", policy.obs_dim), ("n_actions", policy.n_actions)):
            if key in meta and int(meta[key]) != want:
                raise PolicyFileError(f"{source!r}: metadata {key}={meta[key]} but the weights say {want}")
        return policy

    # ------------------------------------------------------------ forward
    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the network sees it (float32, like SB3's ``VecNormalize``)."""
        x = np.asarray(obs, dtype=np.float64)
        if self.obs_mean is not None:
            x = np.clip((x - self.obs_mean) / self._obs_scale, -self.obs_clip, self.obs_clip)
        return x.astype(np.float32)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """Normalised logits (log-probabilities), float64, shape ``(A,)`` or ``(N, A)``."""
        x = np.asarray(obs)
        if x.shape[-1:] != (self.obs_dim,) or x.ndim not in (1, 2):
            raise ValueError(f"obs must have shape ({self.obs_dim},) or (N, {self.obs_dim}), got {x.shape}")
        h = self.normalize(x).astype(np.float64)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if i < last:
                h = self._act(h)
        return _log_softmax(h)

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """``softmax(logits(obs))`` (the core's softmax)."""
        return softmax(self.logits(obs))

    def act(self, obs: np.ndarray, deterministic: bool = True) -> int:
        """The most likely action, or (``deterministic=False``) a sample from the policy."""
        z = self.logits(obs)
        if z.ndim != 1:
            raise ValueError("act() takes a single observation; use logits() for a batch")
        if deterministic:
            return int(np.argmax(z))
        p = softmax(z)
        return int(self.rng.choice(len(p), p=p))

    def reset(self, seed: Optional[int] = None) -> None:
        """Start an episode: reseeds the sampler of :meth:`act` when ``seed`` is given."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    @property
    def env_kwargs(self) -> Dict[str, Any]:
        """The SafeNav kwargs the policy was trained with (from the metadata)."""
        return dict(self.metadata.get("env_kwargs", {}))

    def __repr__(self) -> str:
        widths = [w.shape[0] for w in self.weights[:-1]]
        return (
            f"NumpyPolicy(obs_dim={self.obs_dim}, hidden={widths}, n_actions={self.n_actions}, "
            f"activation={self.activation!r}, normalized={self.obs_mean is not None})"
        )


def load_shipped_policy(seed: Optional[int] = None) -> NumpyPolicy:
    """The PPO policy shipped with the package (trained on SafeNav-v0 without specs)."""
    if not SHIPPED_POLICY_PATH.is_file():
        raise PolicyFileError(
            f"the shipped policy file is missing: {str(SHIPPED_POLICY_PATH)!r} "
            "(was the package data included in the install?)"
        )
    return NumpyPolicy.load(SHIPPED_POLICY_PATH, seed=seed)


def load_policy(path: PathLike, vecnormalize: Optional[PathLike] = None, seed: Optional[int] = None) -> NumpyPolicy:
    """A policy from a ``.npz`` (numpy only) or an SB3 model ``.zip`` (needs torch).

    For a zip, observation statistics come from ``vecnormalize`` (a pickled
    SB3 ``VecNormalize``) or, when not given, from ``<stem>_vecnormalize.pkl``
    or ``vecnormalize.pkl`` next to the zip if there is one (what
    ``examples/train_ppo.py`` writes)."""
    p = Path(path)
    if not p.is_file():
        raise PolicyFileError(f"policy file not found: {str(p)!r}")
    if p.suffix == ".npz":
        return NumpyPolicy.load(p, seed=seed)
    if p.suffix == ".zip":
        if vecnormalize is None:
            vecnormalize = find_vecnormalize(p)
        return NumpyPolicy.from_arrays(sb3_policy_arrays(p, vecnormalize), seed=seed, source=str(p))
    raise PolicyFileError(f"unknown policy file type {p.suffix!r} for {str(p)!r}: expected .npz or an SB3 .zip")


# ---------------------------------------------------------------- export
def find_vecnormalize(model_zip: PathLike) -> Optional[Path]:
    """The VecNormalize pickle saved beside an SB3 zip: ``<stem>_vecnormalize.pkl``, else ``vecnormalize.pkl``."""
    zp = Path(model_zip)
    for cand in (zp.parent / f"{zp.stem}_vecnormalize.pkl", zp.parent / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


def _vecnormalize_stats(vecnormalize: Any) -> Optional[Dict[str, Any]]:
    """mean/var/epsilon/clip of an SB3 VecNormalize (object or pickle path), None if norm_obs is off."""
    if isinstance(vecnormalize, (str, os.PathLike)):
        vp = Path(vecnormalize)
        if not vp.is_file():
            raise PolicyFileError(f"VecNormalize file not found: {str(vp)!r}")
        with open(vp, "rb") as fh:
            vecnormalize = pickle.load(fh)
    if not getattr(vecnormalize, "norm_obs", False):
        return None
    rms = vecnormalize.obs_rms
    if isinstance(rms, dict):
        raise PolicyFileError("dict observation spaces are not supported")
    return {
        "mean": np.asarray(rms.mean, dtype=np.float64),
        "var": np.asarray(rms.var, dtype=np.float64),
        "epsilon": float(vecnormalize.epsilon),
        "clip": float(vecnormalize.clip_obs),
    }


def sb3_policy_arrays(
    model: Any,
    vecnormalize: Any = None,
    metadata: Optional[Dict[str, Any]] = None,
) -> Dict[str, np.ndarray]:
    """The ``.npz`` layout of an SB3 actor-critic policy's actor (imports torch).

    ``model``: a loaded SB3 model (``PPO``, ``MaskablePPO``, ...), its policy, or
    the path of a saved model zip (read with SB3's ``load_from_zip_file``, so
    the policy class does not matter). ``vecnormalize``: an SB3
    ``VecNormalize`` or the path of its pickle (``VecNormalize.save``), or None.
    ``metadata`` entries are added to the file's metadata (JSON-able)."""
    import torch  # noqa: F401  (lazy: only exporting needs torch)

    meta: Dict[str, Any] = {}
    if isinstance(model, (str, os.PathLike)):
        from stable_baselines3.common.save_util import load_from_zip_file

        zp = Path(model)
        if not zp.is_file():
            raise PolicyFileError(f"SB3 model file not found: {str(zp)!r}")
        try:
            data, params, _ = load_from_zip_file(zp, device="cpu", print_system_info=False)
        except Exception as exc:
            raise PolicyFileError(f"{str(zp)!r} is not a readable SB3 model zip ({exc})") from exc
        if data is None or "policy" not in params:
            raise PolicyFileError(f"{str(zp)!r} has no policy parameters")
        policy_state: Any = params["policy"]
        state = {k: v.detach().cpu().numpy() for k, v in policy_state.items()}
        kwargs = data.get("policy_kwargs") or {}
        act_cls = kwargs.get("activation_fn")
        act_name = act_cls.__name__ if act_cls is not None else "Tanh"  # ActorCriticPolicy's default
        if kwargs.get("features_extractor_class") not in (None,) and kwargs[
            "features_extractor_class"
        ].__name__ != "FlattenExtractor":
            raise PolicyFileError("only the default FlattenExtractor feature extractor is supported")
        meta["sb3_class"] = str(data.get("policy_class", ""))
        meta["num_timesteps"] = int(data.get("num_timesteps", 0))
        obs_space, act_space = data.get("observation_space"), data.get("action_space")
    else:
        policy = getattr(model, "policy", model)
        state = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
        act_name = type(policy.activation_fn()).__name__ if hasattr(policy, "activation_fn") else "Tanh"
        fe = getattr(policy, "features_extractor", None)
        if fe is not None and type(fe).__name__ != "FlattenExtractor":
            raise PolicyFileError("only the default FlattenExtractor feature extractor is supported")
        meta["sb3_class"] = type(policy).__name__
        if hasattr(model, "num_timesteps"):
            meta["num_timesteps"] = int(model.num_timesteps)
        obs_space, act_space = policy.observation_space, policy.action_space
    if act_name not in _TORCH_ACTIVATIONS:
        raise PolicyFileError(f"unsupported activation {act_name}; supported: {', '.join(_TORCH_ACTIVATIONS)}")
    if act_space is None or not hasattr(act_space, "n"):
        raise PolicyFileError(f"only Discrete action spaces are supported, got {act_space!r}")
    if obs_space is None or len(getattr(obs_space, "shape", ()) or ()) != 1:
        raise PolicyFileError(f"only 1-D Box observations are supported, got {obs_space!r}")
    extra = [k for k in state if k.startswith(("features_extractor.", "pi_features_extractor.")) and state[k].size]
    if extra:
        raise PolicyFileError(f"feature extractors with parameters are not supported ({extra[:3]})")

    # hidden layers of the actor: mlp_extractor.policy_net.<i>.weight, in Sequential order
    idx = sorted(
        int(k.split(".")[2])
        for k in state
        if k.startswith("mlp_extractor.policy_net.") and k.endswith(".weight")
    )
    weights = [state[f"mlp_extractor.policy_net.{i}.weight"] for i in idx]
    biases = [state[f"mlp_extractor.policy_net.{i}.bias"] for i in idx]
    if "action_net.weight" not in state:
        raise PolicyFileError("no action_net in the policy parameters (not an SB3 actor-critic policy?)")
    weights.append(state["action_net.weight"])
    biases.append(state["action_net.bias"])

    arrays: Dict[str, np.ndarray] = {"n_layers": np.array(len(weights))}
    for i, (w, b) in enumerate(zip(weights, biases)):
        arrays[f"w{i}"] = np.asarray(w, dtype=np.float32)
        arrays[f"b{i}"] = np.asarray(b, dtype=np.float32)
    meta.update(
        format_version=FORMAT_VERSION,
        obs_dim=int(weights[0].shape[1]),
        n_actions=int(weights[-1].shape[0]),
        hidden=[int(w.shape[0]) for w in weights[:-1]],
        activation=_TORCH_ACTIVATIONS[act_name],
    )
    if int(act_space.n) != meta["n_actions"] or int(obs_space.shape[0]) != meta["obs_dim"]:
        raise PolicyFileError("the policy's spaces do not match its weights")
    stats = _vecnormalize_stats(vecnormalize) if vecnormalize is not None else None
    if stats is not None:
        if stats["mean"].shape != (meta["obs_dim"],):
            raise PolicyFileError(f"VecNormalize statistics have shape {stats['mean'].shape}, expected ({meta['obs_dim']},)")
        arrays["obs_mean"] = stats["mean"]
        arrays["obs_var"] = stats["var"]
        meta["obs_epsilon"] = stats["epsilon"]
        meta["obs_clip"] = stats["clip"]
    meta["obs_normalized"] = stats is not None
    meta.update(metadata or {})
    arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True))
    return arrays


def export_sb3_policy(
    model_zip_path: PathLike,
    out_npz: PathLike,
    vecnormalize: Optional[PathLike] = None,
    metadata: Optional[Dict[str, Any]] = None,
) -> Path:
    """Export the actor of a saved SB3 model to a numpy ``.npz`` (imports torch lazily).

    ``vecnormalize``: the pickle of the training ``VecNormalize`` (its
    observation statistics go into the file); default: ``vecnormalize.pkl``
    (``<stem>_vecnormalize.pkl`` or ``vecnormalize.pkl``) next to the zip if
    it exists. ``metadata``: extra JSON-able entries (e.g.
    training env kwargs, commit, steps, success rate). Returns the output path."""
    zp = Path(model_zip_path)
    if vecnormalize is None:
        vecnormalize = find_vecnormalize(zp)
    arrays = sb3_policy_arrays(zp, vecnormalize, metadata)
    out = Path(out_npz)
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    out.write_bytes(buf.getvalue())
    NumpyPolicy.load(out)  # round-trip check
    return out


# ---------------------------------------------------------------- evaluation
def rollout(
    policy: Any,
    episodes: int = 10,
    seed: int = 1_000_000,
    env_kwargs: Optional[Dict[str, Any]] = None,
    deterministic: bool = True,
) -> Dict[str, Any]:
    """Run ``policy`` on seeded SafeNav episodes (seeds ``seed .. seed+episodes-1``).

    ``policy`` has ``act(obs, deterministic=...)`` (e.g. :class:`NumpyPolicy`).
    ``env_kwargs`` default to the policy's training kwargs (metadata).
    Returns ``{"success_rate", "successes", "episodes", "mean_length", "lengths"}``."""
    from safedec_env.nav.envs.safenav import SafeNavEnv

    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    kw = dict(getattr(policy, "env_kwargs", {}) or {}) if env_kwargs is None else dict(env_kwargs)
    if "layout_size" in kw and kw["layout_size"] is not None:
        kw["layout_size"] = tuple(kw["layout_size"])
    env = SafeNavEnv(**kw)
    successes, lengths = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        if hasattr(policy, "reset"):
            policy.reset(seed=seed + i)
        done, n = False, 0
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, deterministic=deterministic))
            done = terminated or truncated
            n += 1
        successes.append(bool(info["success"]))
        lengths.append(n)
    env.close()
    return {
        "success_rate": float(np.mean(successes)),
        "successes": int(np.sum(successes)),
        "episodes": episodes,
        "mean_length": float(np.mean(lengths)),
        "lengths": lengths,
    }
