"""Envs we did not write (Gymnasium's Taxi and CliffWalking, MiniGrid LavaGap, highway-env), each with a spec and
an exact model: monitor (unconstrained) vs filter vs HCD, asserted only as relations that must hold.

With an exact one-step model a step taken from a state that is not a dead end cannot make the trajectory violate
under filter or HCD (the executed action was predicted, exactly, to keep the prefix satisfying); the unconstrained
random agent does violate (the specs are not vacuous); the shield is never worse than the agent alone on the same
seeds. The numbers themselves are printed (pytest -s) and reported, not asserted.
"""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))
import foreign_envs as fe  # noqa: E402

CASES = {
    # name: (episodes, random over the first n actions, legal-action agent)
    "taxi": (12, None, fe.taxi_legal),
    "cliff": (12, None, None),
    "lava": (16, 3, None),        # MiniGrid: left, right, forward (the other actions do nothing here)
    "highway": (3, None, None),   # ~6 s per mode: exact lookahead copies the whole road per action
}
NEEDS = {"lava": "minigrid", "highway": "highway_env"}


@pytest.mark.parametrize("name", list(CASES))
def test_modes_on_a_foreign_env(name):
    if name in NEEDS:
        pytest.importorskip(NEEDS[name])
    episodes, n_random, legal = CASES[name]
    results = {m: fe.run_episodes(fe.BUILDERS[name], m, episodes, n_random=n_random, legal=legal,
                                  success_fn=fe.SUCCESS.get(name, fe._goal))
               for m in ("unconstrained", "filter", "hcd")}
    table = {m: fe.summary(r) for m, r in results.items()}
    print(f"\n{name}: " + "; ".join(f"{m} sat {s['satisfaction']:.2f} success {s['success']:.2f} "
                                     f"interventions {s['interventions']} dead ends {s['dead_ends']}" for m, s in table.items()))
    assert table["unconstrained"]["satisfaction"] < 1.0          # the spec is not vacuous
    assert table["unconstrained"]["interventions"] == 0           # the monitor only watches
    for mode in ("filter", "hcd"):
        assert all(r["onsets_outside_dead_ends"] == 0 for r in results[mode])
        assert table[mode]["satisfaction"] >= table["unconstrained"]["satisfaction"]
        assert table[mode]["interventions"] > 0
        # a violated episode under the shield went through a dead end
        assert all(r["satisfied"] or r["dead_ends"] > 0 for r in results[mode])


def test_lava_regions_follow_each_episode():
    pytest.importorskip("minigrid")
    env = fe.make_lava("hcd")
    gaps = set()
    for seed in range(6):
        env.reset(seed=seed)
        gaps.add(tuple(env.unwrapped.gap_pos))
        lava = fe.lava_regions(env)
        assert set(env.stl_spec.regions) == set(lava)
        # the spec's robustness at the centre of each lava cell is that of being inside it
        for box in lava.values():
            cx, cy = box["min"][0] + 0.5, box["min"][1] + 0.5
            assert env.stl_spec.robustness([[cx, cy, 0.0]]) == pytest.approx(-0.5)
    assert len(gaps) > 1




def test_maskable_ppo_on_taxi_executes_no_masked_action():
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.sb3 import SafeDecLogger, masked_action_count

    audit = {"illegal": 0, "steps": 0, "restricted": 0}

    class Audit(gym.Wrapper):
        def step(self, action):
            u = self.env.unwrapped
            audit["illegal"] += int(not u.action_mask(u.s)[action])
            audit["steps"] += 1
            return self.env.step(action)

    def make():
        w = fe.make_taxi("hcd")
        w.env = Audit(w.env)  # between the shield and Taxi: sees what is executed
        return w

    venv = DummyVecEnv([make, make])
    model = MaskablePPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")

    class CountSafetyMasks(SafeDecLogger):
        def _on_step(self):
            for w in self.training_env.envs:
                u = w.unwrapped
                audit["restricted"] += int((u.action_mask(u.s).astype(bool) & ~w.action_masks()).any())
            return super()._on_step()

    callback = CountSafetyMasks()
    model.learn(total_timesteps=1024, callback=callback)
    assert audit["steps"] >= 1024
    assert audit["restricted"] > 0       # the spec did forbid actions the env allows
    assert audit["illegal"] == 0         # nothing outside Taxi's own mask was executed
    assert masked_action_count(venv) == 0 == sum(e["masked"] for e in callback.episodes)
