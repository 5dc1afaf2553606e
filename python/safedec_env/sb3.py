"""stable-baselines3 glue for SafeDec (optional extra: needs torch, stable-baselines3; sb3-contrib for MaskablePPO).

Importing :mod:`safedec_env` never imports this module or torch.

Three ways to use a :class:`~safedec_env.wrapper.SafeDecWrapper` with SB3:

1. **HCD while training** with sb3-contrib's ``MaskablePPO``: nothing to do,
   the wrapper's ``action_masks()`` is what MaskablePPO queries (through
   ``DummyVecEnv``/``SubprocVecEnv`` too). :func:`masked_action_count` reads
   how many executed actions were masked over the wrappers' lives (0 under
   MaskablePPO), and :class:`SafeDecLogger` records each finished episode's
   safety statistics (``info["safedec"]["episode"]``) to SB3's logger
   (TensorBoard, CSV, stdout).
2. **Decoding a trained model without retraining** (the paper's setting):
   :class:`SafeDecAgent` takes the logits of a PPO/A2C/MaskablePPO policy (or
   a DQN's Q-values as logits) and hands them to each env's shield
   (``SafeDecWrapper.decide``: the wrapper's mode, margin, fallback); its
   ``predict`` has SB3's signature, so ``evaluate_policy(agent, venv)`` works.
3. **Training with RCD**: :class:`RCDPolicy` (an ``ActorCriticPolicy`` for
   PPO/A2C) adds the RCD bias to its logits in the forward pass. The bias is a
   function of the observation only: ``sd.ShieldObservation(wrapper,
   rcd_obs_key="robustness")`` puts the candidates' robustness (A,) into a
   ``Dict`` observation, the rollout buffer stores it, and the policy
   recomputes the identical bias when PPO re-evaluates the stored actions, so
   the stored log-probabilities and the re-evaluated ones agree and the PPO
   ratio is exact. The bias is ``sd.rcd(0, r, alpha, beta)``, computed by the
   core: ``beta * exp(alpha * r)`` relative to its largest entry (softmax is
   shift-invariant), exact at any robustness; entries of probability 0
   (``-inf``) are clamped to -1e8 (as sb3-contrib does for masks), so no NaN
   reaches the gradients. The robustness key is excluded from the
   features extractor (robustness may be +-inf).
"""

from __future__ import annotations

import functools
from typing import Any, Optional

import numpy as np

import safedec_env._core as _core

__all__ = [
    "SafeDecAgent", "RCDPolicy", "ExcludeKeyExtractor", "SafeDecLogger", "rcd_log_bias", "find_wrapper",
    "masked_action_count", "episode_records",
]

_NEG = -1e8


def find_wrapper(env: Any) -> Any:
    """The SafeDecWrapper inside ``env`` (a gymnasium env chain), or None."""
    from safedec_env.wrapper import SafeDecWrapper

    e = env
    while e is not None:
        if isinstance(e, SafeDecWrapper):
            return e
        e = getattr(e, "env", None)
    return None


def rcd_log_bias(r: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """``sd.rcd(0, r, alpha, beta)``: the RCD bias relative to its largest entry, (B, A) or (A,), -inf clamped to -1e8.

    >>> import numpy as np
    >>> b = rcd_log_bias(np.array([[0.0, 1.0]]), 1.0, 1.0)
    >>> bool(np.isclose(b[0, 1] - b[0, 0], np.e - 1.0))
    True
    """
    r = np.asarray(r, dtype=np.float64)
    return np.maximum(_core.rcd(np.zeros_like(r), r, alpha, beta), _NEG)



def _require() -> None:
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:  # pragma: no cover - the extra is missing
        raise ImportError(
            "safedec_env.sb3 needs torch and stable-baselines3: pip install torch stable-baselines3 sb3-contrib"
        ) from exc


@functools.lru_cache(maxsize=None)
def _torch_classes() -> dict:
    """Build the torch-dependent classes on first use (so this module imports without torch)."""
    _require()
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, FlattenExtractor

    class ExcludeKeyExtractor(BaseFeaturesExtractor):
        """A features extractor over a ``Dict`` observation without one key (the robustness).

        One remaining key: ``FlattenExtractor`` of it; several: ``CombinedExtractor``.
        """

        def __init__(self, observation_space: spaces.Dict, exclude: str = "robustness"):
            if not isinstance(observation_space, spaces.Dict) or exclude not in observation_space.spaces:
                raise ValueError(f"ExcludeKeyExtractor needs a Dict observation with the key {exclude!r}, got {observation_space}")
            rest = {k: v for k, v in observation_space.spaces.items() if k != exclude}
            if len(rest) == 1:
                (key, space), = rest.items()
                inner: BaseFeaturesExtractor = FlattenExtractor(space)
                self_key: Optional[str] = key
            else:
                inner = CombinedExtractor(spaces.Dict(rest))
                self_key = None
            super().__init__(observation_space, inner.features_dim)
            self.inner = inner
            self.key = self_key
            self.exclude = exclude

        def forward(self, observations: Any) -> th.Tensor:
            if self.key is not None:
                return self.inner(observations[self.key])
            return self.inner({k: v for k, v in observations.items() if k != self.exclude})


    class RCDPolicy(ActorCriticPolicy):
        """An ``ActorCriticPolicy`` whose categorical logits are ``z + RCD bias(obs[rcd_key])``.

        Use with PPO/A2C on a ``ShieldObservation(SafeDecWrapper(...), rcd_obs_key=rcd_key)`` env:
        ``PPO(RCDPolicy, env, policy_kwargs=dict(alpha=1.0, beta=1.0))``. The
        sampled actions are distributed as ``sd.rcd(z, r, alpha, beta)`` and the
        log-probs PPO stores are the ones it re-evaluates.
        """

        def __init__(
            self,
            observation_space: spaces.Space,
            action_space: spaces.Space,
            lr_schedule: Any,
            *args: Any,
            rcd_key: str = "robustness",
            alpha: float = 1.0,
            beta: float = 1.0,
            **kwargs: Any,
        ):
            if not isinstance(action_space, spaces.Discrete):
                raise TypeError(f"RCDPolicy needs a Discrete action space, got {action_space}")
            if not isinstance(observation_space, spaces.Dict) or rcd_key not in observation_space.spaces:
                raise TypeError(
                    f"RCDPolicy needs a Dict observation with the key {rcd_key!r}: wrap the env with "
                    f"sd.ShieldObservation(SafeDecWrapper(...), rcd_obs_key={rcd_key!r})"
                )
            kwargs.setdefault("features_extractor_class", ExcludeKeyExtractor)
            fe_kwargs = dict(kwargs.pop("features_extractor_kwargs", None) or {})
            if kwargs["features_extractor_class"] is ExcludeKeyExtractor:
                fe_kwargs.setdefault("exclude", rcd_key)
            kwargs["features_extractor_kwargs"] = fe_kwargs
            self.rcd_key, self.alpha, self.beta = rcd_key, float(alpha), float(beta)
            self._rcd_bias: Optional[th.Tensor] = None
            super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)

        def _get_constructor_parameters(self) -> dict:
            data = super()._get_constructor_parameters()
            data.update(rcd_key=self.rcd_key, alpha=self.alpha, beta=self.beta)
            return data

        def rcd_bias(self, obs: Any) -> th.Tensor:
            """The bias (B, A) for a batch of Dict observations (a tensor on the policy's device)."""
            r = obs[self.rcd_key]
            r_np = r.detach().cpu().numpy().astype(np.float64) if isinstance(r, th.Tensor) else np.asarray(r, np.float64)
            if r_np.ndim == 1:
                r_np = r_np[None, :]
            bias = rcd_log_bias(r_np, self.alpha, self.beta)
            return th.as_tensor(bias, dtype=th.float32, device=self.device)

        def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Any:
            logits = self.action_net(latent_pi)
            if self._rcd_bias is not None:
                logits = logits + self._rcd_bias
            return self.action_dist.proba_distribution(action_logits=logits)

        def forward(self, obs: Any, deterministic: bool = False) -> Any:
            self._rcd_bias = self.rcd_bias(obs)
            try:
                return super().forward(obs, deterministic)
            finally:
                self._rcd_bias = None

        def evaluate_actions(self, obs: Any, actions: th.Tensor) -> Any:
            self._rcd_bias = self.rcd_bias(obs)
            try:
                return super().evaluate_actions(obs, actions)
            finally:
                self._rcd_bias = None

        def get_distribution(self, obs: Any) -> Any:
            self._rcd_bias = self.rcd_bias(obs)
            try:
                return super().get_distribution(obs)
            finally:
                self._rcd_bias = None

    from stable_baselines3.common.callbacks import BaseCallback

    class SafeDecLogger(BaseCallback):
        """Record each finished episode's safety statistics to SB3's logger (TensorBoard, CSV, stdout).

        Reads ``info["safedec"]["episode"]`` from the final step's info of
        every env (delivered there by the wrapper, so a vector env's
        autoreset cannot lose it) and records the means over the episodes
        finished since the last dump, under ``prefix/`` (default
        ``safedec/``): ``satisfied``, ``trajectory_robustness`` (finite values
        only), ``cost``, ``cost_robustness``, ``interventions``, ``masked``,
        ``dead_ends``, ``steps``; and the running totals
        ``safedec/episodes`` and ``safedec/masked_total`` (masked actions
        executed since training began). ``episodes`` keeps every record.

        ``model.learn(..., callback=SafeDecLogger())``.
        """

        def __init__(self, prefix: str = "safedec", verbose: int = 0):
            super().__init__(verbose)
            self.prefix = prefix
            self.episodes: list = []
            self.masked_total = 0

        def _on_step(self) -> bool:
            records = episode_records(self.locals.get("infos", ()))
            for ep in records:
                self.episodes.append(ep)
                self.masked_total += int(ep["masked"])
                for key in ("satisfied", "cost", "cost_robustness", "interventions", "masked", "dead_ends", "steps"):
                    self.logger.record_mean(f"{self.prefix}/{key}", float(ep[key]))
                if np.isfinite(ep["trajectory_robustness"]):
                    self.logger.record_mean(f"{self.prefix}/trajectory_robustness", float(ep["trajectory_robustness"]))
            if records:
                self.logger.record(f"{self.prefix}/episodes", len(self.episodes))
                self.logger.record(f"{self.prefix}/masked_total", self.masked_total)
            return True

    for cls in (ExcludeKeyExtractor, RCDPolicy, SafeDecLogger):
        cls.__module__ = __name__
        cls.__qualname__ = cls.__name__
    return {"ExcludeKeyExtractor": ExcludeKeyExtractor, "RCDPolicy": RCDPolicy, "SafeDecLogger": SafeDecLogger}


def episode_records(infos: Any) -> list:
    """The episode statistics (``info["safedec"]["episode"]``) in a list of infos (an SB3 VecEnv's step).

    >>> episode_records([{"safedec": {"episode": {"masked": 0}}}, {"safedec": {}}, {}])
    [{'masked': 0}]
    """
    out = []
    for info in infos:
        ep = info.get("safedec", {}).get("episode") if isinstance(info, dict) else None
        if ep is not None:
            out.append(ep)
    return out


def __getattr__(name: str) -> Any:
    if name in ("ExcludeKeyExtractor", "RCDPolicy", "SafeDecLogger"):
        cls = _torch_classes()[name]
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _is_sb3_vecenv(env: Any) -> bool:
    from stable_baselines3.common.vec_env import VecEnv

    return isinstance(env, VecEnv)


def _is_gym_vector(env: Any) -> bool:
    import gymnasium as gym

    return isinstance(env, gym.vector.VectorEnv)


def masked_action_count(env: Any) -> int:
    """Masked actions executed over the lives of the wrappers in ``env`` (a wrapper chain or a vector env):
    every episode, finished or current, so a vector env's autoreset does not zero it.

    Under sb3-contrib's ``MaskablePPO`` it is 0 (the policy never picks a masked action)."""
    if _is_sb3_vecenv(env) or _is_gym_vector(env):
        return int(sum(env.get_attr("total_masked")))
    wrapper = find_wrapper(env)
    if wrapper is None:
        raise TypeError(f"masked_action_count needs a SafeDecWrapper (or a vector env of them), got {type(env).__name__}")
    return int(wrapper.total_masked)


def model_logits(model: Any, obs: Any) -> tuple:
    """A trained model's logits (B, A) for ``obs`` (DQN: its Q-values) and
    whether ``obs`` was a batch."""
    import torch as th

    policy = model.policy
    obs_t, vectorized = policy.obs_to_tensor(obs)
    with th.no_grad():
        if hasattr(policy, "q_net"):
            z = policy.q_net(obs_t)
        else:
            z = policy.get_distribution(obs_t).distribution.logits
    return z.detach().cpu().numpy().astype(np.float64), vectorized


class SafeDecAgent:
    """Decode a trained SB3 model's action distribution under each env's shield, without retraining.

    ``model``: PPO, A2C, MaskablePPO (logits of ``policy.get_distribution``)
    or DQN (Q-values as logits). ``env``: the ``SafeDecWrapper`` (or a chain
    containing it) the observations come from, or a vector env of them (an
    SB3 ``VecEnv``, or gymnasium's ``SyncVectorEnv``). Each ``predict`` hands
    the logits to the env's shield (``SafeDecWrapper.decide``), which decodes
    them under the wrapper's mode, margin and fallback with the candidates'
    robustness of the current state (so call ``predict`` on the observation
    the env returned last, as every SB3 loop does); the next ``step`` executes
    the decision as decided. ``mode``: the wrapper's (checked if given).

    ``predict(obs, state=None, episode_start=None, deterministic=True)``
    returns ``(actions, None)`` like SB3 models: greedy decoding when
    deterministic, else sampled (seeded by ``seed``; the core couples the
    draw with the agent's own draw, so an intervention is reported only when
    the mode changed the action). ``last`` holds the last batch's decisions
    (a dict of arrays: action, agent_action, intervened, masked, dead_end, probs).
    """

    def __init__(self, model: Any, env: Any, mode: Optional[str] = None, seed: Optional[int] = None):
        _require()
        self.model, self.env = model, env
        if _is_sb3_vecenv(env):
            modes = env.get_attr("mode")
            self._decide = self._decide_sb3_vec
        elif _is_gym_vector(env):
            subenvs = getattr(env, "envs", None)
            if subenvs is None:
                raise TypeError(
                    f"SafeDecAgent cannot reach the shields inside {type(env).__name__} (gymnasium's vector call() gives "
                    "every env the same arguments): use gymnasium.vector.SyncVectorEnv, or an SB3 SubprocVecEnv"
                )
            self._wrappers = [find_wrapper(e) for e in subenvs]
            if any(w is None for w in self._wrappers):
                raise TypeError("SafeDecAgent needs every env of the vector env to contain a SafeDecWrapper")
            modes = [w.mode for w in self._wrappers]
            self._decide = self._decide_wrappers
        else:
            wrapper = find_wrapper(env)
            if wrapper is None:
                raise TypeError("SafeDecAgent needs a SafeDecWrapper (or a vector env of them) as env")
            self._wrappers = [wrapper]
            modes = [wrapper.mode]
            self._decide = self._decide_wrappers
        if mode is not None and any(m != mode for m in modes):
            raise _core.InvalidArgumentError(
                f"SafeDecAgent(mode={mode!r}) but the wrapper decodes with mode {modes[0]!r}: the shield owns the mode, "
                f"so create the SafeDecWrapper with mode={mode!r} (or leave mode unset here)"
            )
        self.mode = modes[0]
        self.rng = np.random.default_rng(seed)
        self.last: Optional[dict] = None

    def logits(self, obs: Any) -> tuple:
        """The model's logits (B, A) (DQN: Q-values) and whether ``obs`` was a batch."""
        return model_logits(self.model, obs)

    def _seeds(self, n: int, deterministic: bool) -> list:
        return [None] * n if deterministic else [int(s) for s in self.rng.integers(0, 2**63, size=n)]

    def _decide_wrappers(self, z: np.ndarray, deterministic: bool) -> list:
        seeds = self._seeds(len(z), deterministic)
        return [w.decide(row, greedy=deterministic, seed=s) for w, row, s in zip(self._wrappers, z, seeds)]

    def _decide_sb3_vec(self, z: np.ndarray, deterministic: bool) -> list:
        seeds = self._seeds(len(z), deterministic)
        return [self.env.env_method("safedec_decide", row, deterministic, s, indices=[i])[0] for i, (row, s) in enumerate(zip(z, seeds))]

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple:
        z, vectorized = self.logits(observation)
        decisions = self._decide(z, bool(deterministic))
        if len(decisions) != len(z):
            raise _core.ShapeError(f"{len(z)} observations but {len(decisions)} envs: is env the one the observations come from?")
        self.last = {
            "action": np.array([d.action for d in decisions], dtype=np.int64),
            "agent_action": np.array([d.agent_action for d in decisions], dtype=np.int64),
            "intervened": np.array([d.intervened for d in decisions]),
            "masked": np.array([d.masked for d in decisions]),
            "dead_end": np.array([d.dead_end for d in decisions]),
            "probs": np.stack([d.probs for d in decisions]),
            "mode": self.mode,
        }
        actions = self.last["action"]
        if not vectorized:
            actions = actions[0]
        return actions, state
