"""What an env *is* at one moment, compared before a lookahead and after its restore.

A probe of the unwrapped env is a flat map from a path (``env.grid.grid[13].cur_pos``) to a comparable
leaf: the state the spec reads, the observation (when the env can produce it without stepping), the
state of the env's own generator and a fingerprint of every object reachable from the env's attributes
(numbers and strings by value; sequences, small arrays and dicts element by element; large arrays by
their bytes; other objects by their type and attributes; an object reached a second time by the path it
was first seen at, so shared objects must stay shared). Numbers compare by value whatever their type and
a sequence whatever its kind (a snapshot may give back the agent's position as a tuple of ints where the
env had an array), so only what the env *is* can differ, not how a snapshot spelled it. Rendering, spaces and
code are not the env's dynamic state and are skipped. Two probes differ exactly where restoring a snapshot
did not put the env back.
"""

from __future__ import annotations

import collections
import re
import types
from typing import Any, Callable, Dict, List, Optional

import numpy as np

__all__ = ["probe", "differences"]

#: Attribute names that are never the env's dynamic state: its generator (swapped by the lookahead and
#: compared on its own, below), rendering and configuration objects.
SKIPPED = frozenset({
    "_np_random", "np_random", "_np_random_seed", "window", "clock", "screen", "viewer", "surf", "renderer",
    "render_mode", "spec", "metadata", "observation_space", "action_space", "mission_space",
})

#: A walk stops descending here: deep enough for a grid of objects or a road of vehicles.
MAX_DEPTH = 12
#: Leaves recorded at most; the rest of a huge object graph is not compared (said in the probe).
MAX_LEAVES = 200_000

#: Arrays up to this size are compared element by element (as sequences), larger ones by their bytes.
SMALL_ARRAY = 64

_OPAQUE = (types.ModuleType, types.FunctionType, types.BuiltinFunctionType, types.MethodType, type)


def _is_opaque(obj: Any) -> bool:
    if isinstance(obj, _OPAQUE):
        return True
    module = type(obj).__module__ or ""
    # rendering surfaces and spaces hold no dynamic state of the env
    return module.startswith(("pygame", "gymnasium.spaces", "OpenGL"))


def fingerprint(root: Any, name: str, out: Dict[str, Any]) -> None:
    """Adds ``root``'s leaves to ``out`` under paths starting with ``name``."""
    seen: Dict[int, str] = {}
    stack: List[tuple] = [(name, root, 0)]
    keep = [root]  # objects stay alive during the walk, so no id is reused
    while stack:
        if len(out) >= MAX_LEAVES:
            out[f"{name}..."] = "not compared further (too many objects)"
            return
        path, obj, depth = stack.pop()
        if obj is None or isinstance(obj, (str, bytes)):
            out[path] = obj
            continue
        if isinstance(obj, (bool, int, float, np.bool_, np.number)):
            out[path] = _number(obj)
            continue
        if isinstance(obj, np.ndarray) and obj.dtype != object and obj.size > SMALL_ARRAY:
            out[path] = ("array", obj.shape, np.asarray(obj, dtype=np.float64).tobytes())
            continue
        if _is_opaque(obj):
            out[path] = ("opaque", type(obj).__qualname__)
            continue
        # identity matters for what can change in place (an obstacle in `obstacles` and in the grid must stay
        # one object); a tuple or an array is compared by value wherever it is
        if not isinstance(obj, (tuple, np.ndarray)):
            if id(obj) in seen:
                out[path] = ("same object as", seen[id(obj)])
                continue
            seen[id(obj)] = path
            keep.append(obj)
        if depth >= MAX_DEPTH:
            out[path] = ("deeper than compared", type(obj).__qualname__)
            continue
        if isinstance(obj, np.ndarray):
            obj = obj.tolist() if obj.ndim else obj.item()
            if not isinstance(obj, list):
                stack.append((path, obj, depth))
                continue
        if isinstance(obj, (list, tuple, collections.deque)):
            out[path] = ("sequence", len(obj))
            stack.extend((f"{path}[{i}]", v, depth + 1) for i, v in reversed(list(enumerate(obj))))
        elif isinstance(obj, dict):
            out[path] = ("dict", len(obj))
            stack.extend((f"{path}[{k!r}]", v, depth + 1) for k, v in reversed(list(obj.items())) if k not in SKIPPED)
        elif isinstance(obj, (set, frozenset)):
            out[path] = ("set", tuple(sorted(map(repr, obj))))
        else:
            attributes = dict(getattr(obj, "__dict__", {}))
            for slot in getattr(type(obj), "__slots__", ()):
                if hasattr(obj, slot):
                    attributes[slot] = getattr(obj, slot)
            out[path] = ("object", type(obj).__qualname__)
            stack.extend((f"{path}.{k}", v, depth + 1) for k, v in reversed(list(attributes.items())) if k not in SKIPPED)


def _number(v: Any) -> tuple:
    if isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
        return ("number", int(v))
    f = float(v)
    return ("number", int(f)) if f.is_integer() and abs(f) < 2.0**53 else ("number", f.hex())


def probe(u: Any, state: Callable[[Any], Any], observe: Optional[Callable[[Any], Any]]) -> Dict[str, Any]:
    """The unwrapped env ``u`` now: ``state(u)``, ``observe(u)`` if given, its generator's state, its objects."""
    out: Dict[str, Any] = {}
    fingerprint(np.asarray(state(u), dtype=np.float64), "state", out)
    if observe is not None:
        fingerprint(observe(u), "observation", out)
    generator = getattr(u, "_np_random", None)
    if generator is not None:
        fingerprint(generator.bit_generator.state, "env.np_random", out)
    fingerprint(u, "env", out)
    return out


def _show(value: Any) -> str:
    if isinstance(value, tuple) and value and value[0] == "array":
        _, shape, raw = value
        text = f"an array of shape {shape}: {np.frombuffer(raw).reshape(shape).ravel()[:8].tolist()}..."
    elif isinstance(value, tuple) and value and value[0] == "number":
        text = repr(value[1]) if isinstance(value[1], int) else repr(float.fromhex(value[1]))
    elif isinstance(value, tuple) and value and value[0] == "sequence":
        text = f"a sequence of {value[1]}"
    elif isinstance(value, tuple) and value and value[0] in ("object", "opaque"):
        text = f"a {value[1]}"
    elif isinstance(value, tuple) and value and value[0] == "same object as":
        text = f"the object at {value[1]}"
    else:
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _top(path: str) -> str:
    """The attribute a path is under: ``env.grid`` for ``env.grid.grid[13].type``, ``state`` for ``state[1]``."""
    head, _, rest = path.partition(".")
    if head != "env" or not rest:
        return re.split(r"[.\[]", path)[0]
    return "env." + re.split(r"[.\[]", rest)[0]


def differences(before: Dict[str, Any], after: Dict[str, Any], per_attribute: int = 2) -> List[str]:
    """Where two probes differ: per top-level attribute (``state``, ``observation``, ``env.grid``,
    ``env.obstacles``, ...) the first ``per_attribute`` differences, each a sentence, and how many more;
    what lies under a path already reported (the attributes of an object that appeared or vanished) is
    not repeated."""
    reported: List[str] = []
    groups: Dict[str, List[str]] = {}
    for path in list(before) + [p for p in after if p not in before]:
        b, a = before.get(path, _ABSENT), after.get(path, _ABSENT)
        if b == a or any(path.startswith(r) and path[len(r):len(r) + 1] in (".", "[") for r in reported):
            continue
        reported.append(path)
        shown = lambda v: "absent" if v is _ABSENT else _show(v)  # noqa: E731
        groups.setdefault(_top(path), []).append(f"`{path}` was {shown(b)}, is {shown(a)}")
    out = []
    for top, sentences in groups.items():
        more = f" (and {len(sentences) - per_attribute} more under `{top}`)" if len(sentences) > per_attribute else ""
        out.append("; ".join(sentences[:per_attribute]) + more)
    return out


_ABSENT = object()
