"""Token-by-token decoding of action chunks (safedec_env.sequence, the core's decode/chunk.rs).

The reference below is written independently of the core's loop: it predicts each token's state with the
unicycle, scores every candidate by the closed-form robustness of ``G not in(hazard)`` on the whole trace
(prefix, predicted states, candidate), masks / reweights by the paper's equations and takes the argmax.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import safedec_env as sd

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv  # noqa: E402

CENTER, RADIUS = np.array([0.9, 0.05]), 0.3
REGIONS = {"hazard": {"type": "circle", "center": CENTER.tolist(), "radius": RADIUS}}
SPEC = "G not in(hazard)"
TURN = np.radians(30)
ACTIONS = [{"name": "move_ahead", "forward": 0.25}, {"name": "move_back", "forward": -0.25},
           {"name": "rotate_left", "turn": TURN}, {"name": "rotate_right", "turn": -TURN}, {"name": "end"}]


def unicycle():
    return sd.Unicycle(actions=ACTIONS)


def avoid_robustness(trace: np.ndarray) -> float:
    """rho(G not in(circle)) = min over the trace of (distance to the centre - radius)."""
    return float(np.min(np.hypot(trace[:, 0] - CENTER[0], trace[:, 1] - CENTER[1]) - RADIUS))


class ScriptedPolicy:
    """Logits that depend on the tokens so far (seeded), biased towards move_ahead; records every call."""

    def __init__(self, seed: int, ahead: float = 3.0) -> None:
        self.seed, self.ahead, self.calls = seed, ahead, []

    def next_token_logits(self, tokens_so_far):
        self.calls.append(list(tokens_so_far))
        rng = np.random.default_rng([self.seed, len(tokens_so_far), *tokens_so_far])
        z = rng.normal(size=5)
        z[0] += self.ahead
        return z


def reference_chunk(prefix, state, policy, k, mode, alpha=1.0, beta=1.0, margin=0.0):
    """The paper's step t+j: each token against the state predicted after the tokens before it."""
    model = unicycle()
    tokens, predicted, at, rows = [], [], np.asarray(state, float), []
    for _ in range(k):
        z = np.asarray(policy.next_token_logits(tokens), float)
        succ = model.predict(at)
        r = np.array([avoid_robustness(np.array([*prefix, *predicted, s])) for s in succ])
        if mode == "hcd":
            keep = r >= margin if (r >= margin).any() else r == r.max()
            zz = np.where(keep, z, -np.inf)
        elif mode == "rcd":
            zz = z + beta * np.exp(alpha * r)
        else:
            zz = z
        p = np.exp(zz - zz.max())
        p /= p.sum()
        token = int(np.argmax(p))
        rows.append((r, p))
        tokens.append(token)
        predicted.append(succ[token])
        at = succ[token]
    return tokens, rows


def shield_at(prefix, mode, **options):
    shield = sd.Shield(sd.Spec(SPEC, REGIONS), unicycle(), mode=mode, **options)
    for s in prefix:
        shield.observe(s)
    return shield


PREFIXES = [
    [[0.0, 0.0, 0.0]],
    [[0.0, 0.0, 0.0], [0.25, 0.0, 0.0]],
    [[0.1, -0.3, 0.0], [0.2, -0.3, 0.5]],
]


@pytest.mark.parametrize("mode,options", [("hcd", {}), ("rcd", {"alpha": 2.0, "beta": 3.0}), ("unconstrained", {})])
@pytest.mark.parametrize("k", [1, 3, 8])
@pytest.mark.parametrize("case", range(len(PREFIXES)))
def test_greedy_chunk_equals_step_by_step_reference(mode, options, k, case):
    prefix = [np.array(s, float) for s in PREFIXES[case]]
    shield = shield_at(prefix, mode, **options)
    decoder = sd.ChunkDecoder(k)
    decoder.next_action(shield, ScriptedPolicy(case), prefix[-1])
    got = decoder.last_chunk
    want, rows = reference_chunk(prefix, prefix[-1], ScriptedPolicy(case), k, mode, **options)
    assert got["tokens"].tolist() == want
    for j, (r, p) in enumerate(rows):
        np.testing.assert_allclose(got["robustness"][j], r, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["probs"][j], p, rtol=1e-9, atol=1e-12)


def test_hcd_intervenes_inside_the_chunk_and_the_policy_sees_the_decoded_tokens():
    prefix = [np.array([0.0, 0.0, 0.0])]
    policy = ScriptedPolicy(0, ahead=20.0)  # always wants move_ahead, into the hazard at the third step
    shield = shield_at(prefix, "hcd")
    decoder = sd.ChunkDecoder(8)
    decoder.next_action(shield, policy, prefix[-1])
    chunk = decoder.last_chunk
    assert chunk["intervened"].any() and (chunk["agent_tokens"] == 0).all()
    tokens = chunk["tokens"].tolist()
    assert tokens != [0] * 8
    # token j+1 was proposed given the decoded (not the proposed) tokens 1..j
    assert policy.calls == [tokens[:j] for j in range(8)]
    # every planned state is safe
    assert (chunk["robustness"][np.arange(8), chunk["tokens"]] >= 0).all()
    assert avoid_robustness(np.array([*prefix, *chunk["states"][1:]])) >= 0


@pytest.mark.parametrize("mode", ["hcd", "rcd"])
def test_sampled_chunk_draws_from_the_reference_distribution_and_is_deterministic(mode):
    prefix = [np.array([0.0, 0.0, 0.0])]
    runs = []
    for _ in range(2):
        decoder = sd.ChunkDecoder(6, seed=7)
        decoder.next_action(shield_at(prefix, mode), ScriptedPolicy(3, ahead=1.0), prefix[-1])
        runs.append(decoder.last_chunk)
    assert runs[0]["tokens"].tolist() == runs[1]["tokens"].tolist()
    got = runs[0]
    # the reference distribution of each token given the tokens the core drew before it
    model, at, predicted, policy = unicycle(), prefix[-1], [], ScriptedPolicy(3, ahead=1.0)
    for j, token in enumerate(got["tokens"].tolist()):
        z = policy.next_token_logits(got["tokens"][:j].tolist())
        succ = model.predict(at)
        r = np.array([avoid_robustness(np.array([*prefix, *predicted, s])) for s in succ])
        zz = np.where(r >= 0, z, -np.inf) if mode == "hcd" else z + np.exp(r)
        p = np.exp(zz - zz.max())
        np.testing.assert_allclose(got["probs"][j], p / p.sum(), rtol=1e-9, atol=1e-12)
        assert p[token] > 0
        predicted.append(succ[token])
        at = succ[token]


def test_replan_executes_only_the_first_m_tokens():
    prefix = [np.array([0.0, 0.0, 0.0])]
    shield = shield_at(prefix, "hcd")
    decoder = sd.ChunkDecoder(8, execute=3)
    first = decoder.next_action(shield, ScriptedPolicy(1), prefix[-1])
    assert decoder.replanned and decoder.planned == decoder.last_chunk["tokens"][1:3].tolist()
    assert first == decoder.last_chunk["tokens"][0]
    with pytest.raises(sd.InvalidArgumentError, match="execute"):
        sd.ChunkDecoder(4, execute=5)
    with pytest.raises(sd.InvalidArgumentError, match="at least one token"):
        sd.ChunkDecoder(0)


class HistoryPolicy(ScriptedPolicy):
    """A sequence policy that keeps the episode's executed actions as its context."""

    def reset(self):
        self.history = []

    def observe(self, obs, executed_action):
        self.history.append(executed_action)


@pytest.mark.parametrize("noise", [None, (0.05, 0.15)])
def test_the_executed_actions_go_back_into_the_policy_context(noise):
    env = sd.SafeDecWrapper(PointNavEnv(max_steps=25, noise=noise), mode="hcd")
    policy = HistoryPolicy(5, ahead=20.0)  # proposes move_ahead through the hazard
    out = sd.run_sequence_episode(env, policy, chunk=4, seed=3)
    proposals = [0] * out["steps"]
    assert policy.history == [None, *out["executed"]]
    assert out["executed"] != proposals  # the shield changed what the policy proposed ...
    assert env.shield.episode["satisfied"]


def test_the_episode_loop_reports_every_step_to_its_hook():
    env = sd.SafeDecWrapper(PointNavEnv(max_steps=25), mode="hcd")
    records = []
    out = sd.run_sequence_episode(env, HistoryPolicy(5, ahead=20.0), chunk=4, seed=3, on_step=records.append)
    assert [r["step"] for r in records] == list(range(out["steps"] + 1))  # the reset, then every step
    steps = records[1:]
    assert [r["executed"] for r in steps] == out["executed"] and [r["proposed"] for r in steps] == out["proposed"]
    assert [r["token"] for r in steps] == [i % 4 for i in range(out["steps"])]  # whole chunks, none cut short here
    # greedy, and the policy's own choice is always move_ahead (0): an executed token is an intervention iff it is
    # another action (counted here from the actions alone, not from the decoder's flags)
    assert out["interventions"] == sum(a != 0 for a in out["executed"]) > 0
    assert sum(r["intervened"] for r in steps) == out["interventions"]
    assert out["dead_ends"] == sum(r["dead_end"] for r in steps)
    assert out["seconds"] == pytest.approx(sum(r["seconds"] for r in steps)) and out["seconds"] >= 0.0


def test_a_policy_without_next_token_logits_is_refused():
    with pytest.raises(TypeError, match="next_token_logits"):
        sd.SequenceDecoder(object())
    shield = shield_at([np.zeros(3)], "hcd")
    with pytest.raises(TypeError, match="next_token_logits"):
        sd.ChunkDecoder(2).next_action(shield, object(), np.zeros(3))

    class Wrong:
        def next_token_logits(self, tokens):
            return [0.0, 1.0]

    with pytest.raises(sd.ShapeError, match="one logit per action"):
        sd.ChunkDecoder(2).next_action(shield, Wrong(), np.zeros(3))

    class Raising:
        def next_token_logits(self, tokens):
            raise KeyError("boom")

    with pytest.raises(KeyError, match="boom"):
        sd.ChunkDecoder(2).next_action(shield, Raising(), np.zeros(3))


class Frozen:
    """A wrong planning model: no action moves the robot, so every planned token looks safe."""

    def predict(self, state):
        return np.tile(np.asarray(state, float), (5, 1))


def test_a_token_the_shield_replaces_at_execution_is_what_the_policy_remembers():
    env = sd.SafeDecWrapper(PointNavEnv(max_steps=12), mode="hcd")
    policy = HistoryPolicy(5, ahead=20.0)
    decoder = sd.SequenceDecoder(policy, chunk=8, model=Frozen())
    obs, _ = env.reset(seed=0)
    decoder.reset(obs)
    planned, executed, done = [], [], False
    while not done:
        action = decoder.next_action(env.shield, sd.sequence.wrapper_state(env))
        obs, _, terminated, truncated, info = env.step(action)
        planned.append(action)
        executed.append(info["safedec"]["action"])
        decoder.observe(obs, executed[-1])
        done = terminated or truncated
    replaced = [i for i, (p, e) in enumerate(zip(planned, executed)) if p != e]
    assert replaced, "the frozen model's plan walks into the hazard: the shield must replace a token at execution"
    assert policy.history == [None, *executed] != [None, *planned]
    assert env.shield.episode["satisfied"]
