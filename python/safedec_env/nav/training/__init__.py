"""Training SafeNav policies under specs (issue 22): the spec-aware observation as one vector
(:mod:`.spec_vector`), PPO under the shield's mask (:mod:`.ppo_spec`, shipped as ``ppo-spec``) and
the Lagrangian PPO on ``info["cost"]`` (:mod:`.lagrangian`, shipped as ``ppo-lag``).

Torch, stable-baselines3 and sb3-contrib are needed to train (``pip install -e .[sb3]``); the shipped
policies run in numpy (:class:`.spec_vector.SpecPolicy`).
"""
