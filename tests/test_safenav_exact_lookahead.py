"""SafeNav under ``dynamics="simulate"`` (exact lookahead on the env itself, ``scripts/exact_lookahead.py``): the
restore check passes at every step with SafeNav's scratch declared (``SafeNavEnv.safedec_scratch``), each executed
action's simulated successor is the state the real step reaches, float for float, and the spec-vector policy reads
its features through the wrapper's pose."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.dynamics import IncompleteSnapshotError
from safedec_env.nav.envs.safenav import SafeNavEnv
from safedec_env.simulation import SimulationLookahead
from safedec_env.wrapper import SafeDecWrapper

POSE = sd.Pose(position=(0, 1), heading=2)


def test_simulated_successors_are_the_real_steps_and_the_restore_check_passes_every_step():
    env = gym.make("safedec_env/SafeNav-v0", spec="no_return", max_steps=40)
    model = SimulationLookahead(env, verify=True)  # the restore check at every step
    shielded = SafeDecWrapper(env, spec="env", dynamics=model, mode="hcd_novel", pose=POSE)
    assert shielded.pose == POSE
    shielded.reset(seed=250082)
    rng = np.random.default_rng(0)
    u = env.unwrapped
    for _ in range(25):
        successors = model.successors()
        a = int(rng.choice(np.flatnonzero(shielded.action_masks()[:4]))) if shielded.action_masks()[:4].any() else 4
        _, _, term, trunc, _ = shielded.step(a)
        assert np.array_equal(successors[a], np.asarray(u.safedec_state(), dtype=np.float64))
        if term or trunc:
            break


def test_undeclared_scratch_is_taken_for_state(monkeypatch):
    """Without the declaration the same lookahead is refused, naming the buffers: the declaration is what passes."""
    monkeypatch.setattr(SafeNavEnv, "safedec_scratch", ())
    env = gym.make("safedec_env/SafeNav-v0", spec="no_return", max_steps=40)
    shielded = SafeDecWrapper(env, spec="env", dynamics=SimulationLookahead(env, verify=True), mode="hcd", pose=POSE)
    with pytest.raises(IncompleteSnapshotError, match=r"`env\.(_state_buffer|_ray_vec|_ray_geomid|_ray_dist|_waypoints)"):
        shielded.reset(seed=250082)  # the reset's scores are the first lookahead


def test_the_spec_vector_reads_the_wrappers_pose_under_exact_lookahead():
    """The lidar and progress come from the state and the spec, not the dynamics: the same under exact lookahead
    (pose given to the wrapper) as under the Unicycle (which declares its own), on the same reset."""
    from safedec_env.nav.training.spec_vector import reader_of

    def make(**kwargs):
        return SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="no_return", max_steps=40), spec="env",
                              mode="hcd_novel", **kwargs)

    simulated, unicycle = make(dynamics="simulate", pose=POSE), make()
    assert unicycle.pose == unicycle.dynamics.pose == POSE
    obs_sim, _ = simulated.reset(seed=3)
    obs_uni, _ = unicycle.reset(seed=3)
    lidar_sim, progress_sim, _ = reader_of(simulated).read(obs_sim)
    lidar_uni, progress_uni, _ = reader_of(unicycle).read(obs_uni)
    assert lidar_sim.any() and np.array_equal(lidar_sim, lidar_uni) and np.array_equal(progress_sim, progress_uni)
