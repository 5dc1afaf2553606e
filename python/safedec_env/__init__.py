"""safedec-env: decision-time STL safety for Gymnasium environments with discrete actions.

The compiled core (``safedec_env._core``) parses specs, computes robustness
offline and online, predicts candidate states and decodes actions, all owned
per env by one ``Shield``; this package re-exports it and adds the Gymnasium
and stable-baselines3 glue. The MuJoCo ``SafeNav-v0`` study lives beside it in
:mod:`safedec_env.nav` (registered here by name; the library never imports it).

>>> import safedec_env as sd
>>> spec = sd.Spec("G not in(hazard)", regions={"hazard": {"type": "circle", "center": [1.0, 0.0], "radius": 0.5}})
>>> monitor = spec.monitor()
>>> monitor.push([0.0, 0.0, 0.0])
0.5
"""

from safedec_env._core import (
    ChunkDecoder,
    NAMED_SPECS,
    Decision,
    Region,
    Scores,
    Pose,
    Shield,
    ShieldConfig,
    VectorShield,
    Unicycle,
    decode,
    decode_batch,
    hcd,
    lookahead,
    rcd,
    softmax,
    EmptyTraceError,
    IntervalError,
    InternalError,
    InvalidArgumentError,
    LookaheadBudgetWarning,
    LinearCostWarning,
    Monitor,
    RangeWarning,
    NonFiniteError,
    RegionError,
    SafeDecError,
    ShapeError,
    Spec,
    SpecError,
    SpecSyntaxError,
    UnknownRegionError,
    UnknownVariableError,
    __version__,
    named_spec,
    region_distances,
    wrap_angle,
)

from safedec_env.dynamics import (
    CallableDynamics,
    NoisyDynamics,
    OutcomeCallable,
    SimulationLookahead,
    TabularDynamics,
    as_dynamics,
    classic_control,
)
from safedec_env.infinity import InfinityBound
from safedec_env.observation import ShieldObservation
from safedec_env.spec_observation import SpecObservation
from safedec_env.render import ShieldPanel
from safedec_env.sequence import SequenceDecoder, SequencePolicy, run_sequence_episode
from safedec_env.totals import LifetimeTotals
from safedec_env.wrapper import MODES, SafeDecWrapper

#: The SafeNav study's scene (``safedec_env.nav``), registered by name only: making it imports the study.
SAFENAV_ID = "safedec_env/SafeNav-v0"


def register_envs() -> None:
    """Register ``safedec_env/SafeNav-v0`` with Gymnasium (idempotent). The entry point is a string, so
    registering imports nothing of the study (:mod:`safedec_env.nav`); ``gym.make`` imports it."""
    import gymnasium as gym

    if SAFENAV_ID in gym.registry:
        return
    gym.register(
        id=SAFENAV_ID,
        entry_point="safedec_env.nav.envs.safenav:SafeNavEnv",
        # the env truncates at its own ``max_steps`` kwarg, so no TimeLimit here
        max_episode_steps=None,
    )


register_envs()

__all__ = [
    "MODES",
    "NAMED_SPECS",
    "CallableDynamics",
    "SafeDecWrapper",
    "ShieldObservation",
    "SpecObservation",
    "ShieldPanel",
    "InfinityBound",
    "LifetimeTotals",
    "SimulationLookahead",
    "as_dynamics",
    "classic_control",
    "Decision",
    "ChunkDecoder",
    "SequenceDecoder",
    "SequencePolicy",
    "run_sequence_episode",
    "Region",
    "Scores",
    "Pose",
    "Shield",
    "ShieldConfig",
    "VectorShield",
    "Unicycle",
    "decode",
    "decode_batch",
    "hcd",
    "lookahead",
    "rcd",
    "softmax",
    "EmptyTraceError",
    "IntervalError",
    "InternalError",
    "InvalidArgumentError",
    "LookaheadBudgetWarning",
    "Monitor",
    "LinearCostWarning",
    "RangeWarning",
    "NoisyDynamics",
    "OutcomeCallable",
    "TabularDynamics",
    "NonFiniteError",
    "RegionError",
    "SafeDecError",
    "ShapeError",
    "Spec",
    "SpecError",
    "SpecSyntaxError",
    "UnknownRegionError",
    "UnknownVariableError",
    "__version__",
    "named_spec",
    "register_envs",
    "region_distances",
    "wrap_angle",
]
