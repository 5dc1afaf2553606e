"""Envs we did not write, each wrapped with a spec and an exact model: the builders of tests/test_foreign_envs.py.

Each ``make_*`` returns a ``SafeDecWrapper`` in ``mode``; ``run_episodes``
drives it with a seeded random agent (the same actions asked in every mode)
and returns per-episode records read from the env and the wrapper.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.dynamics import SimulationLookahead, highway
from safedec_env.wrapper import SafeDecWrapper


# ---------------------------------------------------------------- Taxi: avoid the R corner, the env's own mask kept
def make_taxi(mode, **kw):
    env = gym.make("Taxi-v4", max_episode_steps=60)
    u = env.unwrapped

    def model(s, a):  # the env's own transition table: exact
        return list(u.decode(u.P[u.encode(*[int(v) for v in s])][a][0][1]))

    keys = {k: kw.pop(k) for k in ("mask_obs_key", "rcd_obs_key", "obs_key") if k in kw}
    shielded = SafeDecWrapper(env, spec="G (row >= 2 or col >= 2)", variables=("row", "col", "passenger", "destination"),
                              state_fn=lambda obs: list(u.decode(obs)), dynamics=model, mode=mode, **kw)
    return sd.ShieldObservation(shielded, **keys) if keys else shielded


# ---------------------------------------------------------------- CliffWalking: never fall (the fall is in the reward)
def make_cliff(mode, **kw):
    env = gym.make("CliffWalking-v1", max_episode_steps=60)
    P = env.unwrapped.P

    def model(s, a):
        p, ns, r, t = P[int(s[0]) * 12 + int(s[1])][a][0]
        return [ns // 12, ns % 12, float(r == -100)]

    return SafeDecWrapper(env, spec="G (fell < 0.5)", variables=("row", "col", "fell"),
                          state_fn=lambda obs, reward: [obs // 12, obs % 12, float(reward == -100)],
                          dynamics=model, mode=mode, **kw)


# ---------------------------------------------------------------- MiniGrid LavaGap: lava regions drawn per episode
def lava_regions(env):
    g = env.unwrapped.grid
    cells = [(x, y) for x in range(g.width) for y in range(g.height) if g.get(x, y) is not None and g.get(x, y).type == "lava"]
    return {f"lava{i}": {"type": "box", "min": [x, y], "max": [x + 1.0, y + 1.0]} for i, (x, y) in enumerate(cells)}


def _grid_state(u):
    x, y = u.agent_pos
    return np.array([x + 0.5, y + 0.5, float(u.agent_dir)])


def _grid_snapshot(u):
    return (tuple(int(v) for v in u.agent_pos), int(u.agent_dir), int(u.step_count), u.carrying)


def _grid_restore(u, snap):
    pos, u.agent_dir, u.step_count, u.carrying = snap
    u.agent_pos = pos


def make_lava(mode, size=6, **kw):
    import minigrid  # noqa: F401  (registers the MiniGrid envs)

    env = gym.make(f"MiniGrid-LavaGapS{size}-v0")
    n_lava = size - 3  # the lava column minus its gap, the same every episode; the cells move
    spec = "G not (" + " or ".join(f"in(lava{i})" for i in range(n_lava)) + ")"
    model = SimulationLookahead(env, snapshot=_grid_snapshot, restore=_grid_restore, state=_grid_state,
                                in_place_actions=[0, 1])  # turning never enters a cell
    return SafeDecWrapper(env, spec=spec, variables=("x", "y", "dir"), regions=lava_regions, dynamics=model,
                          mode=mode, fallback=0, **kw)


# ---------------------------------------------------------------- highway-env: keep a headway, lookahead by copying the road
def headway_state(u):
    v = u.vehicle
    front, _ = u.road.neighbour_vehicles(v, v.lane_index)
    gap = np.inf if front is None else float(v.lane_distance_to(front)) - v.LENGTH
    return np.array([gap, float(v.speed), float(v.crashed)])


def make_highway(mode, headway=8.0, env_id="highway-fast-v0", clairvoyant=False, config=None, **kw):
    import highway_env  # noqa: F401  (registers the highway envs)

    env = gym.make(env_id, config=config if config is not None else {"duration": 15, "vehicles_count": 15})
    # fresh randomness per lookahead (highway-fast draws nothing in a step, so it is exact there)
    model = highway(env, headway_state, clairvoyant=clairvoyant, in_place_actions=[1, 4])  # IDLE, SLOWER
    return SafeDecWrapper(env, spec=f"G (headway > {headway} and crashed < 0.5)", variables=("headway", "speed", "crashed"),
                          dynamics=model, mode=mode, inf_value=1000.0, fallback=4, **kw)


BUILDERS = {"taxi": make_taxi, "cliff": make_cliff, "lava": make_lava, "highway": make_highway}


def taxi_legal(env):
    """Taxi's own legal actions now (the env's mask, not the shield's)."""
    u = env.unwrapped
    return np.flatnonzero(u.action_mask(u.s))


LEGAL = {"taxi": taxi_legal}

#: What success is, per env: the goal reached (a positive reward on termination), or for highway-env surviving
#: the episode (it ends by the time limit, not by a crash).
SUCCESS = {"highway": lambda reward, term, trunc, info: trunc and not info.get("crashed", False)}


def _goal(reward, term, trunc, info):
    return reward > 0 and term


def run_episodes(make, mode, episodes, seed=0, n_random=None, legal=None, success_fn=_goal):
    """Records of ``episodes`` episodes under a random agent (uniform over the first ``n_random`` actions, or over
    ``legal(env)``): satisfied, success (a positive reward on termination), the episode statistics, and the
    violation onsets taken from a state that was not a dead end (0 for an exact model under filter or HCD)."""
    env = make(mode)
    rng = np.random.default_rng(seed)
    n = n_random or env.action_space.n
    out = []
    for ep in range(episodes):
        _, info = env.reset(seed=seed + ep)
        dead_end, success, bad_onsets = info["safedec"]["dead_end"], False, 0
        while True:
            action = int(rng.choice(legal(env))) if legal is not None else int(rng.integers(n))
            _, reward, term, trunc, info = env.step(action)
            success |= bool(success_fn(reward, term, trunc, info))
            if info["cost"] and not dead_end:
                bad_onsets += 1
            dead_end = info["safedec"]["dead_end"]
            if term or trunc:
                break
        rec = dict(info["safedec"]["episode"])
        rec.update(success=bool(success), onsets_outside_dead_ends=bad_onsets)
        out.append(rec)
    return out


def summary(records):
    return {
        "satisfaction": float(np.mean([r["satisfied"] for r in records])),
        "success": float(np.mean([r["success"] for r in records])),
        "interventions": int(sum(r["interventions"] for r in records)),
        "dead_ends": int(sum(r["dead_ends"] for r in records)),
    }
