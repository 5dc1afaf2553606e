"""Type stubs of the compiled core (checked against it by mypy.stubtest in the tests)."""

from typing import Any, Callable, Literal, Mapping, Sequence, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "ChunkDecoder",
    "SafeDecError",
    "SpecError",
    "SpecSyntaxError",
    "UnknownVariableError",
    "UnknownRegionError",
    "IntervalError",
    "RegionError",
    "ShapeError",
    "NonFiniteError",
    "EmptyTraceError",
    "LookaheadBudgetWarning",
    "LinearCostWarning",
    "RangeWarning",
    "InvalidArgumentError",
    "InternalError",
    "Spec",
    "Monitor",
    "named_spec",
    "_monitor_from_history",
    "_monitor_from_snapshot",
    "NAMED_SPECS",
    "Unicycle",
    "lookahead",
    "hcd",
    "rcd",
    "softmax",
    "decode",
    "decode_batch",
    "Decision",
    "MODES",
    "COSTS",
    "Shield",
    "ShieldConfig",
    "Pose",
    "SpecFeatures",
    "PRESETS",
    "Scores",
    "VectorShield",
    "_config_from_dict",
    "_scores_from_fields",
    "Region",
    "region_distances",
    "wrap_angle",
    "grid_cost_to_go",
    "grid_astar",
    "grid_descend",
    "grid_components",
    "__version__",
    "suggest",
    "SpecFeatures",
]

__version__: str
NAMED_SPECS: tuple[str, ...]

_Region = Mapping[str, Any]
_ArrayLike = npt.ArrayLike
_Mode = Literal["unconstrained", "filter", "hcd", "rcd", "hcd_keep", "hcd_novel", "rcd_bounded", "rcd_keep"]
_Ranges = Mapping[str, tuple[float | None, float | None]]
_Seed = int | np.random.Generator | None

class SafeDecError(ValueError): ...
class SpecError(SafeDecError): ...
class SpecSyntaxError(SpecError): ...
class UnknownVariableError(SpecError): ...
class UnknownRegionError(SpecError): ...
class IntervalError(SpecError): ...
class RegionError(SafeDecError): ...
class ShapeError(SafeDecError): ...
class NonFiniteError(SafeDecError): ...
class EmptyTraceError(SafeDecError): ...
class LookaheadBudgetWarning(UserWarning): ...
class RangeWarning(UserWarning): ...
class LinearCostWarning(UserWarning): ...
class InvalidArgumentError(SafeDecError): ...
class InternalError(SafeDecError): ...

@final
class Spec:
    """An STL specification over named state variables and planar regions."""

    def __new__(
        cls,
        text: str,
        regions: Mapping[str, _Region] | None = None,
        variables: Sequence[str] | None = None,
        ranges: _Ranges | None = None,
    ) -> Spec: ...
    @property
    def variables(self) -> tuple[str, ...]: ...
    @property
    def ranges(self) -> dict[str, tuple[float, float]]: ...
    def with_ranges(self, ranges: _Ranges) -> Spec: ...
    @property
    def regions(self) -> dict[str, dict[str, Any]]: ...
    @property
    def horizon(self) -> int | None: ...
    def robustness(self, trace: _ArrayLike) -> float: ...
    def robustness_trace(self, trace: _ArrayLike) -> npt.NDArray[np.float64]: ...
    def monitor(self, keep_history: bool = False) -> Monitor: ...
    def tree(self) -> str: ...
    def open_obligations(self) -> list[tuple[str, str, int | None]]: ...
    def linear_cost(self) -> dict[str, Any] | None: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

@final
class Monitor:
    """The online monitor of a spec: push executed states, peek at candidates."""

    def __new__(cls, spec: Spec, keep_history: bool = False) -> Monitor: ...
    @property
    def spec(self) -> Spec: ...
    @property
    def is_incremental(self) -> bool: ...
    @property
    def stored_values(self) -> int: ...
    def push(self, state: _ArrayLike) -> float: ...
    def robustness(self) -> float: ...
    def peek(self, candidates: _ArrayLike) -> npt.NDArray[np.float64]: ...
    def peek_sequences(self, candidates: _ArrayLike) -> npt.NDArray[np.float64]: ...
    def peek_bounds(self, candidates: _ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def peek_sequences_bounds(self, candidates: _ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def bounds(self) -> tuple[float, float]: ...
    def reset(self) -> None: ...
    def history(self) -> npt.NDArray[np.float64]: ...
    def copy(self) -> Monitor: ...
    def __copy__(self) -> Monitor: ...
    def __deepcopy__(self, memo: Any) -> Monitor: ...
    def __len__(self) -> int: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

def named_spec(
    name: str,
    regions: Mapping[str, _Region],
    variables: Sequence[str] | None = None,
    ranges: _Ranges | None = None,
    **roles: str | Sequence[str],
) -> Spec: ...
def _monitor_from_history(spec: Spec, history: _ArrayLike) -> Monitor: ...
def _monitor_from_snapshot(spec: Spec, snapshot: _ArrayLike, history: _ArrayLike | None = None) -> Monitor: ...

@final
class Unicycle:
    """A kinematic unicycle over a discrete table of motion primitives.

    Each primitive moves `forward` metres along the heading and `lateral`
    metres to its left, then turns by `turn` radians; theta wraps into
    (-pi, pi]. `predict`, `rollout`, `rollout_all`, `predict_batch` and
    calling the object are noise-free; only `step` draws the optional
    Gaussian noise (translation_std m on x and y, rotation_std rad on theta)
    from a generator seeded with `seed`. With `footprint=r` the base is a
    disc that stops at the obstacles (`with_obstacles`) and slides along them
    under the contact's Coulomb `friction` (default 0).
    """

    def __new__(
        cls,
        # Required: None raises InvalidArgumentError saying which table to pass.
        actions: Sequence[Mapping[str, Any]] | None = None,
        pose_indices: tuple[int, int, int] = (0, 1, 2),
        state_dim: int = 3,
        noise: tuple[float, float] | None = None,
        seed: int | None = None,
        footprint: float | None = None,
        friction: float | None = None,
    ) -> Unicycle: ...
    @property
    def footprint(self) -> float | None: ...
    @property
    def friction(self) -> float: ...
    @property
    def obstacles(self) -> list[dict[str, Any]]: ...
    def with_obstacles(self, obstacles: Sequence[Mapping[str, Any]]) -> Unicycle:
        """A copy among these obstacles (region dicts); needs a footprint."""
    @property
    def n_actions(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def pose_indices(self) -> tuple[int, int, int]: ...
    @property
    def pose(self) -> Pose: ...
    @property
    def noise(self) -> tuple[float, float] | None: ...
    @property
    def seed(self) -> int: ...
    @property
    def actions(self) -> list[dict[str, Any]]:
        """The table as dicts {"name", "forward", "lateral", "turn"} (a copy)."""
    @property
    def action_names(self) -> list[str]: ...
    @property
    def in_place_actions(self) -> list[int]:
        """Actions that do not translate: the filter's default fallback set."""
    @property
    def no_op_actions(self) -> list[int]:
        """Actions that neither translate nor turn (SafeNav's ``end``): what ``hcd_keep`` keeps by default."""
    def action_index(self, name: str) -> int: ...
    def predict(self, state: _ArrayLike) -> npt.NDArray[np.float64]:
        """Noise-free successors of state (n,) under every action: (A, n)."""
    def predict_batch(self, states: _ArrayLike) -> npt.NDArray[np.float64]:
        """Noise-free successors of (M, n) states: (M, A, n). Releases the GIL."""
    def rollout(self, state: _ArrayLike, actions: Sequence[int]) -> npt.NDArray[np.float64]:
        """States visited by an action sequence (H,): (H, n)."""
    def rollout_all(self, state: _ArrayLike, horizon: int) -> npt.NDArray[np.float64]:
        """Every sequence of `horizon` actions, rolled out: (A**H, H, n), first action slowest."""
    def step(self, state: _ArrayLike, action: int) -> npt.NDArray[np.float64]:
        """One step of the true system: f(state, action) plus the configured noise."""
    def reseed(self, seed: int) -> None: ...
    def __call__(self, state: _ArrayLike, action: int) -> npt.NDArray[np.float64]:
        """The noise-free f(state, action) -> next state (n,)."""
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], tuple[int, int]]: ...
    def __setstate__(self, state: tuple[int, int]) -> None: ...

@final
class Decision:
    """One decoding step: the executed action, the agent's own choice, whether
    the mode changed it, whether the mode masks the agent's action, whether it
    was a dead end, whether masked actions are enforced, and the adjusted
    distribution."""

    def __new__(
        cls,
        action: int,
        agent_action: int,
        intervened: bool,
        dead_end: bool,
        probs: Sequence[float],
        mode: str,
        masked: bool = False,
        enforced: bool = True,
    ) -> Decision: ...
    @property
    def action(self) -> int: ...
    @property
    def agent_action(self) -> int: ...
    @property
    def intervened(self) -> bool: ...
    @property
    def masked(self) -> bool: ...
    @property
    def enforced(self) -> bool: ...
    @property
    def dead_end(self) -> bool: ...
    @property
    def mode(self) -> str: ...
    @property
    def probs(self) -> npt.NDArray[np.float64]: ...
    def to_dict(self) -> dict[str, Any]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

def hcd(logits: _ArrayLike, r: _ArrayLike, margin: float = 0.0) -> npt.NDArray[np.float64]:
    """Logits with every action of r < margin set to -inf; (A,) or (B, A)."""

def rcd(logits: _ArrayLike, r: _ArrayLike, alpha: float = 1.0, beta: float = 1.0) -> npt.NDArray[np.float64]:
    """RCD's logits, logits + beta * exp(alpha * r) shifted by the largest bias (softmax gives the distribution); (A,) or (B, A)."""

def softmax(z: _ArrayLike) -> npt.NDArray[np.float64]:
    """Numerically safe softmax over the last axis; -inf gets 0."""

def decode(
    logits: _ArrayLike,
    r: _ArrayLike,
    mode: _Mode = "hcd",
    greedy: bool = True,
    seed: _Seed = None,
    visits: Sequence[float] | None = None,
    *,
    alpha: float = 1.0,
    beta: float = 1.0,
    margin: float = 0.0,
    fallback: int | None = None,
    in_place: Sequence[int] | None = None,
    keep: Sequence[int] | None = None,
    keep_mass: bool = False,
    novelty: float | None = None,
    kappa: float | None = None,
    bias: Literal["exp", "bounded"] | None = None,
) -> Decision:
    """Decode one step's logits (A,) with the robustness (A,) of each action's
    predicted next state; returns a `Decision`. The options are the
    decoders' settings of `ShieldConfig` (any other setting is refused);
    `kappa` is the former name of `novelty`'s weight.

    `mode`: "hcd" (mask `r < margin`), "rcd" (`softmax(z + beta*exp(alpha*r))`),
    "filter" (the agent's action unless `r < margin`, then the fallback:
    `fallback` if it reaches the margin, else the most robust of `in_place`
    (e.g. `Unicycle.in_place_actions`) if it does, else the most robust action
    overall), "hcd_keep" (HCD, but the `keep` actions, e.g. `end`, keep the
    agent's probability and the masked mass goes to the other safe actions),
    "hcd_novel" (hcd_keep with those actions weighted by
    `exp(-novelty * visits)`, `visits` (A,) the visit counts of their predicted
    next poses), "rcd_bounded" (`softmax(z + beta*(1 - exp(-alpha*r)))`),
    "rcd_keep" (the `keep` actions keep the agent's probability, the other
    actions share the rest in proportion to `p * exp(beta*(1 - exp(-alpha*r))
    - novelty * visits)`),
    or "unconstrained". `greedy=True` takes the argmax; `greedy=False`
    samples with `seed`: an int (a fresh seeded generator for this call), a
    `numpy.random.Generator` (three uniforms drawn from it, e.g. an env's
    `np_random`), or None (fresh entropy). When sampling, the agent's own draw
    is kept whenever the mode allows it (maximal coupling), so `intervened`
    means the mode really changed the action.
    """

def decode_batch(
    logits: _ArrayLike,
    r: _ArrayLike,
    mode: _Mode = "hcd",
    greedy: bool = True,
    seed: _Seed = None,
    visits: Sequence[float] | None = None,
    *,
    alpha: float = 1.0,
    beta: float = 1.0,
    margin: float = 0.0,
    fallback: int | None = None,
    in_place: Sequence[int] | None = None,
    keep: Sequence[int] | None = None,
    keep_mass: bool = False,
    novelty: float | None = None,
    kappa: float | None = None,
    bias: Literal["exp", "bounded"] | None = None,
) -> dict[str, Any]:
    """`decode` over (B, A): `Decision`'s fields as arrays ("action", "agent_action":
    int64 (B,); "intervened", "masked", "dead_end", "enforced": bool (B,);
    "probs": (B, A)) and "mode" (str). Releases the GIL."""

def lookahead(
    model: Unicycle | Any,
    state: _ArrayLike,
    horizon: int,
    score: Callable[[npt.NDArray[np.float64]], _ArrayLike],
    margin: float = 0.0,
) -> npt.NDArray[np.float64]:
    """Per first action, the best path-minimum robustness over `horizon`-step
    continuations; `model` is a Unicycle or any object with
    `predict(state) -> (A, n)`; `score` is e.g. `Monitor.peek_sequences`."""

MODES: tuple[str, ...]
COSTS: tuple[str, ...]

@final
class Scores:
    """The scores of the state a shield observed last."""

    @property
    def robustness(self) -> npt.NDArray[np.float64]: ...
    @property
    def mask(self) -> npt.NDArray[np.bool_]: ...
    @property
    def action_mask(self) -> npt.NDArray[np.int8]: ...
    @property
    def bias(self) -> npt.NDArray[np.float64]: ...
    @property
    def dead_end(self) -> bool: ...
    @property
    def prefix_robustness(self) -> float: ...
    def to_dict(self) -> dict[str, Any]: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

PRESETS: tuple[str, ...]

@final
class ShieldConfig:
    """A shield's settings: the one schema Shield, VectorShield and the wrappers take (presets expanded)."""

    def __new__(cls, **options: Any) -> ShieldConfig: ...
    def to_dict(self) -> dict[str, Any]: ...
    def replace(self, **options: Any) -> ShieldConfig: ...
    def validate(self, n_actions: int, pose: Pose | None = None) -> None: ...
    @property
    def label(self) -> str: ...
    @property
    def mode(self) -> str: ...
    def __getattr__(self, name: str) -> Any: ...

@final
class Pose:
    """Which state components are a position and which one is a heading that wraps."""

    def __new__(cls, position: Sequence[int], heading: int | None = None) -> Pose: ...
    @property
    def position(self) -> list[int]: ...
    @property
    def heading(self) -> int | None: ...

@final
class SpecFeatures:
    """The spec's lidar and progress features of the executed states (rust_core/src/features)."""

    def __new__(cls, spec: Spec, pose: Pose, bins: int = 16, max_dist: float | None = ..., exp_gain: float = 1.0) -> SpecFeatures: ...
    @property
    def lidar_shape(self) -> tuple[int, int]: ...
    @property
    def progress_names(self) -> list[str]: ...
    def reset(self) -> None: ...
    def push(self, state: _ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...

def _config_from_dict(options: Mapping[str, Any]) -> ShieldConfig: ...

@final
class ChunkDecoder:
    """Decodes a sequence policy's action chunks token by token under a Shield (``safedec_env.sequence``)."""

    def __new__(cls, chunk: int, execute: int | None = None, seed: int | None = None) -> ChunkDecoder: ...
    @property
    def chunk(self) -> int: ...
    @property
    def execute(self) -> int: ...
    @property
    def seed(self) -> int | None: ...
    @property
    def replanned(self) -> bool: ...
    @property
    def chunks(self) -> int: ...
    @property
    def planned(self) -> list[int]: ...
    @property
    def last_chunk(self) -> dict[str, npt.NDArray[Any]]: ...
    def reset(self, seed: int | None = None) -> None: ...
    def next_action(self, shield: Shield, policy: Any, state: _ArrayLike, model: Any = None) -> int: ...
    def executed(self, action: int) -> None: ...

@final
class Shield:
    """The decision pipeline of one environment: the compiled spec and its online monitor, the dynamics, the
    decoding mode and its parameters (``ShieldConfig``).

    Each env step: ``observe(state)`` pushes the executed state and scores every action's predicted next state
    (``Scores``: robustness, the mask of actions the mode allows, the RCD bias, dead end); then either
    ``decide(logits)`` decodes the agent's logits under the mode, or ``act(action)`` takes a bare action the agent
    chose itself and replaces it by the fallback if the mode does not allow it. Both return a ``Decision``.

    ``mode``: one of ``safedec_env.MODES`` ("unconstrained", "filter", "hcd", "rcd") with options (``keep_mass``,
    ``novelty``, ``bias``, ...) or a preset ("hcd_keep", "hcd_novel", "rcd_bounded", "rcd_keep";
    docs/design/decoders.md). ``dynamics``: a ``Unicycle`` (predicted natively), or None with ``n_actions`` and the
    predictions handed to ``observe``: ``candidates=(A, n)``, a ``model`` with ``predict(state) -> (A, n)``
    (searched to the horizon by the core, which calls it back; with ``n_outcomes`` and ``predict_outcomes``, K
    possible next states per action), ``step_fn(state, action) -> next`` (the core calls it once per action, with
    the values ``actions``) or ``outcomes=(A, K, n)`` with ``weights=(A, K)``, aggregated by ``aggregate``
    ("worst", "mean", "quantile:Q"). ``pose=sd.Pose(...)`` declares a handed-in model's position and heading for
    the pose-based options (``novelty``, ``fault``).

    ``fallback``/``in_place``: the fallback rule's preferred action and candidates (default: the unicycle's in-place
    actions). ``enforce=False`` executes masked actions anyway (to measure an unshielded agent) and says so in every
    decision. ``margins``: one margin per action. ``fault=(window, thresholds, radii)``: after a step whose executed
    action landed farther from its prediction than its threshold, the next ``window`` decisions score each action
    by its worst case within its radius of the prediction (``faulted``, ``model_error``, ``episode["faults"]``); as
    ``fault={"window": .., "thresholds": .., "margins": .., "keep_moving": True}`` an action also needs, while the
    window goes on, some motion (not a no-op of ``keep``) still safe after it, where a motion is left (needs a model:
    ``candidates=`` and ``outcomes=`` are refused); ``"settled_margins": [..]`` (one radius per action) holds from
    the window's first clean step on, and ``"swept": True`` widens the path from the committed position to the
    prediction instead of the prediction alone (a blocked move stops short).
    ``rule``: which robustness of a candidate prefix meets the margin: "possible" (default, the upper bound over
    continuations), "certain" (the lower bound) or "prefix" (the paper's rule). ``max_sequences`` prunes the
    lookahead, ``cost`` says what the last scoring cost, and ``budget_ms`` warns once
    (``LookaheadBudgetWarning``) when a step's scoring takes longer.

    The step record (``step_info``, ``observe(..., info=)``'s ``info["safedec"]`` and ``info["cost"]``) and
    ``episode`` are written by the core (``rust_core/src/shield/record.rs``), the same for ``VectorShield.record``.
    """

    def __new__(
        cls,
        spec: Spec,
        dynamics: Unicycle | None = None,
        n_actions: int | None = None,
        config: ShieldConfig | None = None,
        pose: Pose | None = None,
        **options: Any,
    ) -> Shield: ...
    @property
    def config(self) -> ShieldConfig: ...
    def set_obstacles(self, obstacles: Sequence[Mapping[str, Any]]) -> None:
        """Replace the obstacles of the shield's unicycle (one with a footprint)."""
    def reset(self, spec: Spec | None = None) -> None: ...
    def commit(self, state: _ArrayLike) -> float: ...
    def observe(
        self,
        state: _ArrayLike,
        candidates: _ArrayLike | None = None,
        model: Any = None,
        step_fn: Callable[..., Any] | None = None,
        actions: Sequence[Any] | None = None,
        finished: bool = False,
        allowed: _ArrayLike | None = None,
        outcomes: _ArrayLike | None = None,
        weights: _ArrayLike | None = None,
        info: dict[str, Any] | None = None,
        start: int = 0,
        stepped: bool = True,
    ) -> Scores: ...
    @property
    def cost(self) -> dict[str, Any]: ...
    def finish(self) -> None: ...
    def decide(self, logits: _ArrayLike, greedy: bool = True, seed: Any = None, uniforms: _ArrayLike | None = None) -> Decision: ...
    def act(self, action: int) -> Decision: ...
    @property
    def episode(self) -> dict[str, Any]: ...
    @property
    def step_cost(self) -> float: ...
    @property
    def faulted(self) -> bool: ...
    @property
    def model_error(self) -> float: ...
    def step_info(self, start: int = 0) -> dict[str, Any]: ...
    @staticmethod
    def empty_episode() -> dict[str, Any]:
        """``episode`` of an episode not begun (steps 0, satisfied, trajectory_robustness inf, costs 0, faults 0)."""
    @property
    def scores(self) -> Scores: ...
    @property
    def last_scores(self) -> Scores | None:
        """The object the last ``observe`` returned (None before the first observe of an episode)."""
    @property
    def spec(self) -> Spec: ...
    @property
    def monitor(self) -> Monitor: ...
    @property
    def mode(self) -> str: ...
    @property
    def in_place(self) -> list[int]: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def dynamics(self) -> Unicycle | None: ...
    def __len__(self) -> int: ...
    def __copy__(self) -> Shield: ...
    def __deepcopy__(self, memo: Any) -> Shield: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

@final
class VectorShield:
    """n_envs shields stepped together (a vector env), one core call per step."""

    def __new__(
        cls,
        spec: Spec,
        n_envs: int,
        dynamics: Unicycle | None = None,
        n_actions: int | None = None,
        config: ShieldConfig | None = None,
        pose: Pose | None = None,
        **options: Any,
    ) -> VectorShield: ...
    @property
    def config(self) -> ShieldConfig: ...
    @property
    def n_envs(self) -> int: ...
    @property
    def mode(self) -> str: ...
    def reset(self, index: int | None = None, spec: Spec | None = None, within_step: bool = False) -> None: ...
    def record(self, start: int = 0, per_env: bool = False) -> Any:
        """Every env's step record (``Shield.step_info``'s keys, written by the core): a dict of arrays (B,) / (B, A),
        or with ``per_env`` a list of B dicts."""
    def observe(
        self,
        states: _ArrayLike,
        finished: Sequence[bool] | None = None,
        candidates: _ArrayLike | None = None,
        allowed: _ArrayLike | None = None,
        indices: Sequence[int] | None = None,
    ) -> dict[str, Any]: ...
    @property
    def episode(self) -> dict[str, npt.NDArray[Any]]: ...
    def decide(self, logits: _ArrayLike, greedy: bool = True, seed: Any = None) -> dict[str, Any]:
        """Every env's ``Decision`` fields as arrays: action, agent_action (B,), intervened, masked, dead_end,
        enforced (B,), probs (B, A)."""
    def act(self, actions: Sequence[int]) -> dict[str, Any]:
        """``Shield.act`` for one bare action per env; the same dict as ``decide``."""
    def __len__(self) -> int: ...

def suggest(name: str, known: Sequence[str]) -> str | None: ...
def _scores_from_fields(robustness: Sequence[float], mask: Sequence[bool], bias: Sequence[float], dead_end: bool, prefix_robustness: float) -> Scores: ...
@final
class Region:
    """One validated region of the floor plane (the spec's format) with the core's distances."""

    def __new__(cls, shape: _Region) -> Region: ...
    def signed_distance(self, x: float, y: float) -> float:
        """Euclidean distance to the boundary, positive inside, negative outside."""
    def distance(self, x: float, y: float) -> float:
        """Distance from the point to the region (0 inside)."""
    def signed_distances(self, points: _ArrayLike) -> npt.NDArray[np.float64]:
        """`signed_distance` of every row of an (M, 2) array: (M,)."""
    def distances(self, points: _ArrayLike) -> npt.NDArray[np.float64]:
        """`distance` of every row of an (M, 2) array: (M,)."""
    @property
    def shape(self) -> dict[str, Any]:
        """The shape as a dict in the spec's format (polygons counter-clockwise)."""
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

def region_distances(
    regions: Mapping[str, _Region], points: _ArrayLike, signed: bool = True
) -> npt.NDArray[np.float64]:
    """Distances of (M, 2) points to every region, positive inside when signed: (K, M)."""

def wrap_angle(theta: float) -> float:
    """Wrap an angle (radians) into (-pi, pi]; angles in range come back bit for bit."""

# grid planning (safedec_core::grid)
def grid_cost_to_go(
    blocked: npt.NDArray[np.bool_],
    goals: Sequence[tuple[int, int]],
    cell_cost: _ArrayLike | None = None,
    levels: npt.NDArray[np.int32] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Multi-source Dijkstra from goals over the free cells: (cost, length), inf where unreachable; with levels a
    path never moves to a higher level."""
def grid_astar(
    blocked: npt.NDArray[np.bool_], start: tuple[int, int], goal: tuple[int, int], extra_blocked: npt.NDArray[np.bool_] | None = None
) -> list[tuple[int, int]] | None:
    """A* shortest path (cells, both ends included) or None."""
def grid_descend(
    field: _ArrayLike,
    start: tuple[int, int],
    max_len: int | None = None,
    cell_cost: _ArrayLike | None = None,
    levels: npt.NDArray[np.int32] | None = None,
    blocked: npt.NDArray[np.bool_] | None = None,
) -> list[tuple[int, int]]:
    """Follows a cost-to-go field downhill from start to a cell of value 0; with levels (and the blocked grid
    they were searched on) never up a level."""
def grid_components(blocked: npt.NDArray[np.bool_], extra_blocked: npt.NDArray[np.bool_] | None = None) -> npt.NDArray[np.int32]:
    """Connected-component labels of the free cells (-1 where blocked)."""
