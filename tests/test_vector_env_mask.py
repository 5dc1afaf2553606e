"""The vector wrappers read the envs' own masks from the sources SafeDecWrapper reads (info["action_mask"],
every sub-env's action_masks(), a Dict observation's key), chosen by the same env_mask= rule, and AND them with
the safety mask: no executed action is outside either.

The checks are computed from Taxi itself, not from the wrapper: its legal actions are ``action_mask(s)`` of the
state in the observation, and an action is safe (spec: stay out of the 2 x 2 corner at R) when Taxi's transition
table ``P`` takes it outside the corner.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import safedec_env as sd
from safedec_env.vector import SafeDecVectorWrapper

N = 3
SPEC = "G (row >= 2 or col >= 2)"
VARS = ("row", "col", "passenger", "destination")
TAXI = gym.make("Taxi-v4").unwrapped  # the table and the legal-action function: the same for every Taxi
FEATURES = np.array([list(TAXI.decode(s)) for s in range(TAXI.observation_space.n)], dtype=np.float64)
NEXT = np.array([[TAXI.P[s][a][0][1] for a in range(6)] for s in range(TAXI.observation_space.n)])


def outside(s):
    row, col = FEATURES[s, 0], FEATURES[s, 1]
    return (row >= 2) | (col >= 2)


def legal(s):
    return TAXI.action_mask(int(s)).astype(bool)


def safe(s):
    return outside(NEXT[int(s)])


def taxi_states(s):
    """Batch state_fn: Taxi's discrete states (k,) -> features (k, 4)."""
    return FEATURES[np.asarray(s, dtype=np.int64)]


def taxi_model(states):
    """Batch dynamics: (k, 4) -> (k, 6, 4), Taxi's own table (exact)."""
    idx = [TAXI.encode(*[int(v) for v in row]) for row in states]
    return FEATURES[NEXT[idx]]


class _NoInfoMask(gym.Wrapper):
    """Taxi without its info["action_mask"] (so the info cannot be where the mask is read)."""

    def _legal(self):
        u = self.env.unwrapped
        return u.action_mask(u.s).astype(bool)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        info.pop("action_mask", None)
        return obs, info

    def step(self, a):
        obs, r, term, trunc, info = self.env.step(a)
        info.pop("action_mask", None)
        return obs, r, term, trunc, info


class MaskMethod(_NoInfoMask):
    """Taxi whose legal actions are published only by action_masks() (as MaskablePPO reads them)."""

    def action_masks(self):
        return self._legal()


class MaskInObs(_NoInfoMask):
    """Taxi whose legal actions are published only in a Dict observation, under "action_mask"."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({"obs": env.observation_space, "action_mask": gym.spaces.MultiBinary(6)})

    def _dict(self, obs):
        return {"obs": obs, "action_mask": self._legal().astype(np.int8)}

    def reset(self, **kw):
        obs, info = super().reset(**kw)
        return self._dict(obs), info

    def step(self, a):
        obs, *rest = super().step(a)
        return (self._dict(obs), *rest)


def _taxi():
    return gym.make("Taxi-v4", max_episode_steps=30)


def _method():
    return MaskMethod(_taxi())


def _in_obs():
    return MaskInObs(_taxi())


MAKERS = {"info": _taxi, "method": _method, "obs": _in_obs}


def _discrete(obs):
    return np.asarray(obs["obs"] if isinstance(obs, dict) else obs, dtype=np.int64)


def _state_fn(source):
    return (lambda obs: taxi_states(obs["obs"])) if source == "obs" else taxi_states


def _gym_venv(source, vector="sync", autoreset=AutoresetMode.NEXT_STEP):
    fns = [MAKERS[source]] * N
    if vector == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=autoreset, context="fork")
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=autoreset)


def _sb3_venv(source, vector="dummy"):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [MAKERS[source]] * N
    return SubprocVecEnv(fns, start_method="fork") if vector == "subproc" else DummyVecEnv(fns)


def drive(env, sb3, steps=150, seed=0, same_step=False, env_mask=True):
    """A random agent over all 6 actions; returns the counts of what was asked and executed, checking each step
    that the published mask is Taxi's legal actions AND the safe ones (while the episode satisfies; the safe ones
    alone if ``env_mask`` is False)."""
    rng = np.random.default_rng(seed)
    obs = env.reset() if sb3 else env.reset(seed=seed)[0]
    s = _discrete(obs)
    clean = outside(s)                  # the episode so far never entered the corner
    resetting = np.zeros(N, bool)       # gymnasium NEXT_STEP: the row's action only resets it
    counts = dict(steps=0, illegal_asked=0, unsafe_asked=0, illegal_executed=0, unsafe_executed=0, masks_checked=0)
    for _ in range(steps):
        live = ~resetting
        lg = np.stack([legal(x) for x in s])
        sf = np.stack([safe(x) for x in s])
        mask = np.asarray(env.action_masks(), dtype=bool)
        for i in np.flatnonzero(live & clean):
            np.testing.assert_array_equal(mask[i], (lg[i] if env_mask else True) & sf[i])
            counts["masks_checked"] += 1
        asked = rng.integers(6, size=N)
        if sb3:
            obs, _, dones, infos = env.step(asked)
            executed = np.array([info["safedec"]["action"] for info in infos])
            ended = np.asarray(dones, bool)
        else:
            obs, _, term, trunc, info = env.step(asked)
            executed = np.asarray(info["safedec"]["action"])
            ended = np.asarray(term) | np.asarray(trunc)
        for i in np.flatnonzero(live):
            counts["steps"] += 1
            counts["illegal_asked"] += int(not lg[i][asked[i]])
            counts["unsafe_asked"] += int(lg[i][asked[i]] and not sf[i][asked[i]])
            counts["illegal_executed"] += int(not lg[i][executed[i]])
            counts["unsafe_executed"] += int(clean[i] and not sf[i][executed[i]])
        s_next = _discrete(obs)
        # the rows that reset start a new episode from the state in obs (SB3 and SAME_STEP: now; NEXT_STEP: next step)
        new = ended if (sb3 or same_step) else resetting
        clean = np.where(new, outside(s_next), clean & outside(s_next))
        if not (sb3 or same_step):
            resetting = ended
        s = s_next
    return counts


def _assert_enforced(c):
    assert c["steps"] >= 300 and c["masks_checked"] >= 100
    assert c["illegal_asked"] > 0 and c["unsafe_asked"] > 0  # both masks had something to forbid
    assert c["illegal_executed"] == 0
    assert c["unsafe_executed"] == 0


GYM_CASES = [(source, "sync", mode) for source in ("info", "method", "obs")
             for mode in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)]
GYM_CASES += [("info", "async", AutoresetMode.NEXT_STEP), ("method", "async", AutoresetMode.NEXT_STEP)]  # worker calls


@pytest.mark.parametrize("source, vector, autoreset", GYM_CASES)
def test_gymnasium_vector_executes_nothing_outside_the_env_and_safety_masks(source, vector, autoreset):
    env = SafeDecVectorWrapper(_gym_venv(source, vector, autoreset), spec=SPEC, variables=VARS,
                               state_fn=_state_fn(source), dynamics=taxi_model, mode="hcd")
    try:
        c = drive(env, sb3=False, same_step=autoreset == AutoresetMode.SAME_STEP)
    finally:
        env.close()
    _assert_enforced(c)


@pytest.mark.parametrize("source, vector", [("info", "dummy"), ("method", "dummy"), ("obs", "dummy"), ("method", "subproc")])
def test_sb3_vecenv_executes_nothing_outside_the_env_and_safety_masks(source, vector):
    pytest.importorskip("stable_baselines3")
    from safedec_env.vector import SafeDecVecEnv

    env = SafeDecVecEnv(_sb3_venv(source, vector), spec=SPEC, variables=VARS, state_fn=_state_fn(source),
                        dynamics=taxi_model, mode="hcd")
    try:
        c = drive(env, sb3=True)
    finally:
        env.close()
    _assert_enforced(c)


def test_the_same_env_mask_rule_as_the_single_wrapper():
    # without the env's mask the same agent does execute illegal actions: the checks above can fail
    env = SafeDecVectorWrapper(_gym_venv("method"), spec=SPEC, variables=VARS, state_fn=taxi_states,
                               dynamics=taxi_model, mode="hcd", env_mask=None)
    c = drive(env, sb3=False, env_mask=False)
    assert c["illegal_executed"] > 0 and c["unsafe_executed"] == 0
    kw = dict(spec=SPEC, variables=VARS, state_fn=taxi_states, dynamics=taxi_model)
    with pytest.raises(sd.InvalidArgumentError, match="has no action_masks"):
        SafeDecVectorWrapper(_gym_venv("info"), env_mask="method", **kw)
    with pytest.raises(sd.InvalidArgumentError, match="not a Dict with the key 'action_mask'"):
        SafeDecVectorWrapper(_gym_venv("method"), env_mask="obs", **kw)
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `method`"):
        SafeDecVectorWrapper(_gym_venv("method"), env_mask="methd", **kw)
    # a batch function of (obs, info) is a source too; its shape is checked
    env = SafeDecVectorWrapper(_gym_venv("info"), env_mask=lambda obs, info: np.ones((N, 5)), **kw)
    with pytest.raises(sd.ShapeError, match=r"expected \(3, 6\)"):
        env.reset(seed=0)


def test_a_dict_observation_needs_a_state_fn():
    env = SafeDecVectorWrapper(_gym_venv("obs"), spec=SPEC, variables=VARS, state_fn="obs", dynamics=taxi_model)
    with pytest.raises(TypeError, match="state_fn='obs' needs array observations"):
        env.reset(seed=0)
