"""Sequence policies under a shield: action chunks decoded token by token.

An autoregressive policy (a transformer over the episode's history, an
action-chunking policy) proposes ``k`` action tokens at once, each given the
tokens before it. :class:`SequenceDecoder` decodes such a chunk under a
:class:`~safedec_env.SafeDecWrapper` (or a bare :class:`~safedec_env.Shield`):
token ``j`` is scored from the state the dynamics predict after tokens
``1..j-1``, masked (HCD), reweighted (RCD) or filtered by the wrapper's mode,
drawn, and handed back to the policy before it proposes token ``j + 1``. The
loop, the predictions and the re-plan rule are the core's
(:class:`safedec_env.ChunkDecoder`); this module only connects a policy and a
wrapper to it.

A policy is any object with

- ``next_token_logits(tokens_so_far) -> logits`` (A,): the next token's logits
  given the chunk's tokens decoded so far (a list of ints, empty for the first);
- optionally ``reset()``: a new episode;
- optionally ``observe(obs, executed_action)``: called after the reset (with
  ``executed_action=None``) and after every step, with the action that was
  *executed* (after the shield), so the policy's history holds what happened,
  not what it proposed.

>>> import numpy as np, safedec_env as sd
>>> class Ahead:  # proposes move_ahead, remembers what was executed
...     def reset(self): self.history = []
...     def observe(self, obs, executed_action): self.history.append(executed_action)
...     def next_token_logits(self, tokens_so_far): return np.array([2.0, 0.0, 0.0, 0.0, 0.0])
>>> regions = {"hazard": {"type": "circle", "center": [0.6, 0.0], "radius": 0.3}}
>>> table = [{"name": "ahead", "forward": 0.25}, {"name": "back", "forward": -0.25},
...          {"name": "left", "turn": 0.5}, {"name": "right", "turn": -0.5}, {"name": "end"}]
>>> shield = sd.Shield(sd.Spec("G not in(hazard)", regions), sd.Unicycle(actions=table), mode="hcd")
>>> decoder = sd.SequenceDecoder(Ahead(), chunk=4)
>>> decoder.policy.reset()
>>> _ = shield.observe([0.0, 0.0, 0.0])
>>> decoder.next_action(shield, [0.0, 0.0, 0.0])
0
>>> decoder.last_chunk["tokens"].tolist()
[0, 1, 0, 1]
"""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, List, Optional, Protocol, Sequence

import numpy as np

from safedec_env._core import ChunkDecoder, Shield, Unicycle

__all__ = ["SequencePolicy", "SequenceDecoder", "run_sequence_episode", "wrapper_state"]

#: CPU time of the calling thread (``run_sequence_episode``'s ``seconds``): what decoding costs, not what a busy
#: machine's other processes add to the wall clock meanwhile.
_clock = time.thread_time


def wrapper_state(env: Any) -> np.ndarray:
    """The state ``env`` (a :class:`~safedec_env.SafeDecWrapper`) gave its shield after its last reset or step:
    what :meth:`SequenceDecoder.next_action` decodes from."""
    return np.asarray(env.shield_state, dtype=np.float64)


class SequencePolicy(Protocol):
    """What :class:`SequenceDecoder` calls (``reset`` and ``observe`` are optional)."""

    def next_token_logits(self, tokens_so_far: Sequence[int]) -> np.ndarray: ...


class SequenceDecoder:
    """Decode ``policy``'s chunks of ``chunk`` tokens under a shield; execute the first ``execute`` (default all),
    then decode the next chunk. ``seed``: sample (deterministic under the seed); ``None``: greedy. ``model``: the
    dynamics between a chunk's tokens when the shield has no unicycle (an object with ``predict(state) -> (A, n)``).
    """

    def __init__(self, policy: Any, chunk: int = 8, execute: Optional[int] = None, seed: Optional[int] = None,
                 model: Any = None) -> None:
        if not callable(getattr(policy, "next_token_logits", None)):
            raise TypeError(f"the policy {type(policy).__name__} has no next_token_logits(tokens_so_far) -> logits (A,)")
        self.policy = policy
        self.model = model
        self.decoder = ChunkDecoder(chunk, execute, seed)
        self._observe = getattr(policy, "observe", None)

    chunk = property(lambda self: self.decoder.chunk)
    execute = property(lambda self: self.decoder.execute)
    last_chunk = property(lambda self: self.decoder.last_chunk, doc="The last chunk decoded (``ChunkDecoder.last_chunk``).")

    def reset(self, obs: Any = None, seed: Optional[int] = None) -> None:
        """A new episode: the plan is dropped, the policy reset and shown the first observation."""
        self.decoder.reset(seed)
        reset = getattr(self.policy, "reset", None)
        if reset is not None:
            reset()
        if self._observe is not None and obs is not None:
            self._observe(obs, None)

    def next_action(self, shield: Shield, state: Any) -> int:
        """The action (0..A-1) to execute at ``state``, the state ``shield`` was just observed at."""
        return self.decoder.next_action(shield, self.policy, state, self.model)

    def observe(self, obs: Any, executed_action: int) -> None:
        """After a step: the executed action goes back into the policy's context (and a replaced token ends the plan)."""
        self.decoder.executed(int(executed_action))
        if self._observe is not None:
            self._observe(obs, int(executed_action))


def run_sequence_episode(env: Any, policy: Any, chunk: int = 8, execute: Optional[int] = None, seed: Optional[int] = None,
                         sample_seed: Optional[int] = None, max_steps: Optional[int] = None,
                         on_step: Optional[Callable[[Dict[str, Any]], None]] = None) -> Dict[str, Any]:
    """One episode of ``policy`` on a :class:`~safedec_env.SafeDecWrapper` ``env``, its chunks decoded token by token
    under the wrapper's shield (``sample_seed=None``: greedy).

    Returns ``{"steps", "return", "executed", "proposed", "chunks", "interventions", "dead_ends", "seconds",
    "info"}``: ``proposed`` the decoded tokens handed to the env, ``executed`` what ran after the shield;
    ``interventions`` the executed tokens that decoding changed in their plan or the shield replaced at execution;
    ``dead_ends`` the steps where the plan's token or the executed action had no safe candidate; ``seconds`` the
    calling thread's CPU time in decoding (the policy's forward passes for the chunk included) and ``env.step``.

    ``on_step(record)``, if given, is called after the reset with ``{"step": 0, "obs", "info"}`` and after every
    step (once the policy has seen the executed action) with ``{"step", "proposed", "executed", "token", "plan",
    "intervened", "dead_end", "seconds", "obs", "reward", "terminated", "truncated", "info"}``: ``plan`` the chunk
    the token came from (``ChunkDecoder.last_chunk``), ``token`` its place in it, ``seconds`` this step's share of
    the total."""
    decoder = SequenceDecoder(policy, chunk, execute, sample_seed,
                              model=None if isinstance(env.dynamics, Unicycle) else env.dynamics)
    obs, info = env.reset(seed=seed)
    decoder.reset(obs)
    if on_step is not None:
        on_step({"step": 0, "obs": obs, "info": info})
    proposed: List[int] = []
    executed: List[int] = []
    total, seconds, interventions, dead_ends, token, done, steps = 0.0, 0.0, 0, 0, 0, False, 0
    while not done and (max_steps is None or steps < max_steps):
        start = _clock()
        action = decoder.next_action(env.shield, wrapper_state(env))
        obs, reward, terminated, truncated, info = env.step(action + int(env.action_space.start))
        spent = _clock() - start
        token = 0 if decoder.decoder.replanned else token + 1
        plan, record = decoder.last_chunk, info["safedec"]
        ran = int(record["action"])
        decoder.observe(obs, ran)
        intervened = bool(plan["intervened"][token]) or ran != action
        dead_end = bool(plan["dead_end"][token]) or bool(record["dead_end"])
        proposed.append(action)
        executed.append(ran)
        total += float(reward)
        seconds += spent
        interventions += int(intervened)
        dead_ends += int(dead_end)
        done = terminated or truncated
        steps += 1
        if on_step is not None:
            on_step({"step": steps, "proposed": action, "executed": ran, "token": token, "plan": plan,
                     "intervened": intervened, "dead_end": dead_end, "seconds": spent, "obs": obs, "reward": reward,
                     "terminated": terminated, "truncated": truncated, "info": info})
    return {"steps": steps, "return": total, "executed": executed, "proposed": proposed,
            "chunks": decoder.decoder.chunks, "interventions": interventions, "dead_ends": dead_ends,
            "seconds": seconds, "info": info}
