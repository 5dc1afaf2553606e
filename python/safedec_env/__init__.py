"""safedec-env: decision-time STL safety for Gymnasium environments with discrete actions.

The compiled core (``safedec_env._core``) parses specs, computes robustness
offline and online, predicts candidate states and decodes actions, all owned
per env by one ``Shield``; this package re-exports it and adds the Gymnasium
and stable-baselines3 glue and the MuJoCo ``SafeNav-v0`` scene.

>>> import safedec_env as sd
>>> spec = sd.Spec("G not in(hazard)", regions={"hazard": {"type": "circle", "center": [1.0, 0.0], "radius": 0.5}})
>>> monitor = spec.monitor()
>>> monitor.push([0.0, 0.0, 0.0])
0.5
"""

from safedec_env._core import (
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
from safedec_env.envs import register_envs
from safedec_env.wrapper import MODES, SafeDecWrapper

register_envs()

__all__ = [
    "MODES",
    "NAMED_SPECS",
    "CallableDynamics",
    "SafeDecWrapper",
    "SimulationLookahead",
    "as_dynamics",
    "classic_control",
    "Decision",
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
    "region_distances",
    "wrap_angle",
]
