"""hcd_detour (README "Decoders"): the shield's detour rule through Python, against headings and positions
computed by hand (trigonometry, not the unicycle), pickling mid-episode, the wrapper and the eval config."""

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env import _core
from safedec_env.wrapper import SafeDecWrapper

F, B, L, R, END = 0, 1, 2, 3, 4


def softmax(z):
    e = np.exp(np.asarray(z, dtype=float) - np.max(z))
    return e / e.sum()


def _shield(mode, lo, hi):
    spec = sd.Spec("G not in(hazard)", regions={"hazard": {"type": "box", "min": list(lo), "max": list(hi)}})
    return sd.Shield(spec, dynamics=sd.Unicycle(), mode=mode, kappa=1.0)


def _inside(p, lo, hi):
    return lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]


def _forward_after(k):
    a = math.radians(30.0 * k)
    return (0.25 * math.cos(a), 0.25 * math.sin(a))


def _demoted_by_hand(lo, hi):
    free = lambda k: not _inside(_forward_after(k), lo, hi)  # noqa: E731
    demoted = set()
    if free(0):
        demoted |= {a for a, k in ((L, 1), (R, -1)) if not free(k)}
    else:
        first = {side: next((k for k in range(1, 7) if free(sign * k)), math.inf) for side, sign in ((L, 1), (R, -1))}
        if first[L] < first[R]:
            demoted.add(R)
        elif first[R] < first[L]:
            demoted.add(L)
    return demoted


def _by_hand(z, mask, demoted):
    """The rule's distribution: `end` keeps p; the rest goes to the safe, undemoted moves in proportion to p
    (a fresh episode: no predicted move lands in a visited pose cell)."""
    p = softmax(z)
    q = np.zeros(5)
    q[END] = p[END] if mask[END] else 0.0
    receivers = [a for a in (F, B, L, R) if mask[a] and a not in demoted] or [a for a in (F, B, L, R) if mask[a]]
    total = sum(p[a] for a in receivers)
    for a in receivers:
        q[a] = (1 - q[END]) * p[a] / total
    return q


def test_hcd_detour_is_in_the_one_vocabulary():
    from safedec_env.nav import eval as experiment

    assert "hcd_detour" in _core.MODES and "hcd_detour" in experiment.MODES
    assert experiment.EvalConfig(modes=("hcd_detour",)).validated().modes == ("hcd_detour",)


@pytest.mark.parametrize("lo, hi", [((0.2, -1.0), (1.0, 0.1)), ((0.1, -1.0), (1.0, -0.05)), ((0.2, -0.2), (1.0, 0.2)),
                                    ((5.0, 5.0), (6.0, 6.0))])
def test_the_detour_rule_against_the_geometry(lo, hi):
    z = np.array([0.3, -0.2, 0.1, 0.4, -1.0])
    demoted = _demoted_by_hand(lo, hi)
    shield = _shield("hcd_detour", lo, hi)
    scores = shield.observe(np.zeros(3))
    mask = scores.mask.tolist()
    assert mask[F] == (not _inside(_forward_after(0), lo, hi))
    q = np.asarray(shield.decide(z).probs)
    assert np.allclose(q, _by_hand(z, mask, demoted), atol=1e-12), (q, demoted)
    # hcd_novel in the same scene: the same mask, nothing demoted
    novel = _shield("hcd_novel", lo, hi)
    assert novel.observe(np.zeros(3)).mask.tolist() == mask
    assert np.allclose(np.asarray(novel.decide(z).probs), _by_hand(z, mask, set()), atol=1e-12)
    # pickled after scoring, the copy decides the same (its chains are re-predicted)
    copy = pickle.loads(pickle.dumps(shield))
    assert np.allclose(np.asarray(copy.decide(z).probs), q, atol=1e-12)


def test_hcd_detour_in_the_wrapper_is_deterministic_and_keeps_the_mask():
    def run():
        env = SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), mode="hcd_detour", margin=0.01)
        obs, info = env.reset(seed=5)
        rng = np.random.default_rng(0)
        actions = []
        for _ in range(25):
            d = env.decide(rng.normal(size=5), greedy=False, seed=rng)
            assert np.all(np.isfinite(d.probs)) and info["safedec"]["mask"][d.action]
            obs, _, term, trunc, info = env.step(d.action)
            actions.append(d.action)
            if term or trunc:
                break
        env.close()
        return actions

    assert run() == run()
