"""PPO with RLlib under HCD masks, on SafeNav-v0 and on CartPole-v1.

The SafeDec wrapper scores every action's predicted next state against the
spec; under ``ShieldObservation(..., mask_obs_key="action_mask", obs_key="observations")`` its HCD
mask (the actions that keep ``r >= margin``; at a dead end the most robust
ones) goes into a ``Dict`` observation::

    {"observations": <the env's observation>, "action_mask": Box(0, 1, (A,), float32)}

the layout RLlib's action-masking RL module reads
(``ray.rllib.examples.rl_modules.classes.action_masking_rlm``): it adds
``log(mask)`` to the policy's logits, so PPO samples, and computes its
log-probs and entropy, among the allowed actions only, in rollouts and in
training alike. Sampling runs on ``--env-runners`` Ray actors (2 by default),
each with its own wrapped env.

- SafeNav-v0: the spec family's random regions (``--spec avoid``), the
  unicycle model of the primitives (the wrapper's default dynamics);
- CartPole-v1: a text spec over the cart's state (default
  ``G (abs(theta) < 0.1)``) with exact lookahead by simulation, 6 steps
  (``--horizon``): a push changes the pole's angle only from the second step
  on, so a one-step rule never tells the two actions apart.

Every printed iteration reports the mean return, the share of episodes that
satisfied the spec, the steps whose mask forbade something, and the masked
actions the agent chose (0: the module never samples one; the wrapper would
replace one by its fallback).

RLlib pins an older Gymnasium (1.2.2 with Ray 2.61) than the rest of the
package, so it has its own extra, best in its own virtualenv::

    python -m venv venv-rllib && venv-rllib/bin/pip install ".[rllib]"
    venv-rllib/bin/python examples/rllib_hcd.py --env cartpole --iterations 10
    venv-rllib/bin/python examples/rllib_hcd.py --env safenav --iterations 5

``--address`` (or ``RAY_ADDRESS``) trains on a running Ray cluster.
"""

from __future__ import annotations

import argparse
import os
from typing import Any, Dict, List

import gymnasium as gym
import numpy as np

import safedec_env  # noqa: F401  (registers SafeNav-v0)
from safedec_env.observation import ShieldObservation
from safedec_env.wrapper import SafeDecWrapper

#: The keys RLlib's ActionMaskingTorchRLModule reads.
OBS_KEY, MASK_KEY = "observations", "action_mask"
CARTPOLE_VARIABLES = ("x", "x_dot", "theta", "theta_dot")
DEFAULT_SPECS = {"safenav": "avoid", "cartpole": "G (abs(theta) < 0.1)"}
DEFAULT_HORIZONS = {"safenav": 1, "cartpole": 6}


class RefuseMaskedActions(gym.Wrapper):
    """Raises if the agent chooses an action its last observation's mask
    forbade (as RLlib's own ActionMaskEnv does; the SafeDec wrapper would
    replace it by its fallback): proof that the module masks."""

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._mask = np.asarray(obs[MASK_KEY])
        return obs, info

    def step(self, action: Any):
        if self._mask[int(action)] == 0:
            raise RuntimeError(f"the agent took action {int(action)}, masked by {self._mask.tolist()}")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._mask = np.asarray(obs[MASK_KEY])
        return obs, reward, terminated, truncated, info


def make_env(env_config: Dict[str, Any]) -> gym.Env:
    """The env an RLlib env runner builds: ``env_config`` has ``env``
    (safenav | cartpole), ``spec``, ``max_steps``, ``horizon``, ``margin``,
    ``strict`` (refuse masked actions)."""
    name = env_config.get("env", "cartpole")
    spec = env_config.get("spec") or DEFAULT_SPECS[name]
    if name == "safenav":
        base = gym.make("safedec_env/SafeNav-v0", spec=spec, max_steps=env_config.get("max_steps", 200))
        options: Dict[str, Any] = {"spec": "env"}
    elif name == "cartpole":
        base = gym.make("CartPole-v1", max_episode_steps=env_config.get("max_steps", 200))
        options = {"spec": spec, "variables": CARTPOLE_VARIABLES, "dynamics": "simulate"}
    else:
        raise ValueError(f"unknown env {name!r}; choose safenav or cartpole")
    options["margin"] = env_config.get("margin", 0.0)
    options["horizon"] = env_config.get("horizon") or DEFAULT_HORIZONS[name]
    env: gym.Env = ShieldObservation(SafeDecWrapper(base, mode="hcd", **options), mask_obs_key=MASK_KEY, obs_key=OBS_KEY)
    return RefuseMaskedActions(env) if env_config.get("strict") else env


def _callbacks() -> type:
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class SafeDecMetrics(RLlibCallback):
        """Per episode: spec satisfied (on the executed trajectory); per step:
        whether the mask forbade something, whether the agent chose a masked action."""

        def on_episode_step(self, *, episode, metrics_logger=None, **kwargs) -> None:
            info = episode.get_infos(-1).get("safedec")
            if info is None or info["action"] < 0:  # the reset's info
                return
            metrics_logger.log_value("safedec_masked_actions_taken", int(info["masked"]), reduce="sum")
            previous = episode.get_observations(-2)[MASK_KEY]
            metrics_logger.log_value("safedec_steps_with_a_forbidden_action", int(np.min(previous) == 0), reduce="sum")

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
            info = episode.get_infos(-1).get("safedec", {})
            if "satisfied" in info:
                metrics_logger.log_value("safedec_satisfied", float(info["satisfied"]), reduce="mean", window=100)

    return SafeDecMetrics


def ppo_config(env_config: Dict[str, Any], env_runners: int = 2, batch: int = 2000, seed: int = 0) -> Any:
    """PPO with the action-masking RL module on the wrapped env."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule
    from ray.tune.registry import register_env

    register_env("safedec_hcd", make_env)
    config = (
        PPOConfig()
        .environment("safedec_hcd", env_config=env_config)
        # sample_timeout_s=None: wait for every runner's batch. RLlib's default (60 s) drops a slow runner's
        # samples, so on a loaded machine an iteration could train on nothing (seen in CI beside other jobs)
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=1, rollout_fragment_length="auto",
                     sample_timeout_s=None)
        .training(train_batch_size_per_learner=batch, minibatch_size=min(128, batch), num_epochs=4, lr=3e-4)
        .rl_module(
            rl_module_spec=RLModuleSpec(
                module_class=ActionMaskingTorchRLModule,
                model_config={"head_fcnet_hiddens": [64, 64], "head_fcnet_activation": "tanh"},
            )
        )
        .callbacks(_callbacks())
        .debugging(seed=seed)
    )
    if env_config.get("strict"):
        # A masked action must fail the run, not be absorbed by a restarted env runner.
        config.fault_tolerance(restart_failed_env_runners=False)
    return config


def summary(result: Dict[str, Any]) -> Dict[str, float]:
    runners = result.get("env_runners", {})
    return {
        "steps": float(result.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0))),
        "return": float(runners.get("episode_return_mean", float("nan"))),
        "satisfied": float(runners.get("safedec_satisfied", float("nan"))),
        "forbidding_steps": float(runners.get("safedec_steps_with_a_forbidden_action", 0)),
        "masked_taken": float(runners.get("safedec_masked_actions_taken", 0)),
    }


def train(env_config: Dict[str, Any], iterations: int, env_runners: int = 2, batch: int = 2000, seed: int = 0,
          verbose: bool = True) -> List[Dict[str, float]]:
    """Trains PPO under HCD masks; returns :func:`summary` of each iteration."""
    algo = ppo_config(env_config, env_runners=env_runners, batch=batch, seed=seed).build_algo()
    try:
        history = []
        for i in range(iterations):
            row = summary(algo.train())
            row["env_runners"] = float(algo.env_runner_group.num_remote_env_runners())
            history.append(row)
            if verbose:
                print(f"{env_config['env']} iter {i + 1}: {row['steps']:.0f} steps, return {row['return']:.1f}, "
                      f"spec satisfied {100 * row['satisfied']:.0f} %, steps with a forbidden action "
                      f"{row['forbidding_steps']:.0f}, masked actions chosen {row['masked_taken']:.0f}")
        return history
    finally:
        algo.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=("safenav", "cartpole", "both"), default="both")
    parser.add_argument("--spec", help="SafeNav: a spec family (avoid, ordered, no_return, geofence); CartPole: a text spec")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--env-runners", type=int, default=2)
    parser.add_argument("--batch", type=int, default=2000, help="env steps per training iteration")
    parser.add_argument("--max-steps", type=int, default=200, help="episode step limit")
    parser.add_argument("--margin", type=float, default=0.0)
    parser.add_argument("--horizon", type=int, help="lookahead steps (default: SafeNav 1, the paper's rule; CartPole 6)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--address", default=os.environ.get("RAY_ADDRESS"), help="a running Ray cluster (default: a local Ray)")
    args = parser.parse_args()

    import ray

    if args.address:
        ray.init(address=args.address)
    else:
        # The env runners take a CPU each; the learner runs in this process.
        ray.init(address="local", num_cpus=max(os.cpu_count() or 1, args.env_runners), include_dashboard=False)
    for name in ("cartpole", "safenav") if args.env == "both" else (args.env,):
        env_config = {"env": name, "spec": args.spec if args.env != "both" else None,
                      "max_steps": args.max_steps, "margin": args.margin, "horizon": args.horizon}
        train(env_config, args.iterations, env_runners=args.env_runners, batch=args.batch, seed=args.seed)
    ray.shutdown()


if __name__ == "__main__":
    main()
