"""RLlib: PPO trains under HCD masks with RLlib's action-masking RL module on
two env runners, on CartPole-v1 and SafeNav-v0 (examples/rllib_hcd.py).

Needs the [rllib] extra, which pins an older Gymnasium than the rest: it runs
in its own virtualenv (.ci/run) and is skipped elsewhere."""

import importlib.util
import os
import sys

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("ray.rllib.algorithms.ppo")

pytestmark = pytest.mark.rllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _example():
    spec = importlib.util.spec_from_file_location("rllib_hcd", os.path.join(ROOT, "examples", "rllib_hcd.py"))
    module = importlib.util.module_from_spec(spec)
    # In sys.modules, so that cloudpickle can ship it by value to the env runners.
    sys.modules["rllib_hcd"] = module
    spec.loader.exec_module(module)
    return module


example = _example()


@pytest.fixture(scope="module")
def local_ray():
    import ray
    from ray import cloudpickle

    # The env runners are other processes: they get the example's code by value.
    cloudpickle.register_pickle_by_value(example)
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")
    yield
    ray.shutdown()


@pytest.mark.parametrize("name", ["cartpole", "safenav"])
def test_the_observation_is_the_dict_rllibs_module_reads(name):
    from gymnasium.utils.env_checker import check_env

    from safedec_env.wrapper import SafeDecWrapper

    env = example.make_env({"env": name, "max_steps": 20})
    space = env.observation_space
    assert set(space.spaces) == {"observations", "action_mask"}
    assert space["action_mask"].shape == (env.action_space.n,) and space["action_mask"].dtype == np.float32
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert space.contains(obs)
    shield = env
    while not isinstance(shield, SafeDecWrapper):
        shield = shield.env
    np.testing.assert_array_equal(obs["action_mask"], shield.action_masks().astype(np.float32))


@pytest.mark.parametrize(("name", "batch", "max_steps"), [("cartpole", 400, 200), ("safenav", 80, 25)])
def test_ppo_trains_under_hcd_masks_on_two_env_runners(local_ray, name, batch, max_steps):
    # strict: the env raises (and the run fails) if a masked action is ever taken.
    history = example.train({"env": name, "max_steps": max_steps, "strict": True}, iterations=2,
                            env_runners=2, batch=batch, verbose=False)
    last = history[-1]
    assert last["env_runners"] == 2
    assert last["steps"] >= 2 * batch
    assert last["masked_taken"] == 0
    if name == "cartpole":
        # The mask did forbid actions (hundreds of times): an unmasked policy would have taken some.
        assert sum(row["forbidding_steps"] for row in history) > 20
