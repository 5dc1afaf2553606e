"""What an env *is* at one moment, compared before a lookahead and after its restore.

A probe of the unwrapped env is a flat map from a path (``env.grid.grid[13].cur_pos``) to a comparable
leaf: the state the spec reads, the observation (when the env can produce it without stepping), the
state of the env's own generator and a fingerprint of every object reachable from the env's attributes
(numbers and strings by value; sequences, small arrays and dicts element by element; large arrays by
their bytes; other objects by their type and attributes; an object reached a second time by the path it
was first seen at, so shared objects must stay shared). Numbers compare by value whatever their type and
a sequence whatever its kind (a snapshot may give back the agent's position as a tuple of ints where the
env had an array), so only what the env *is* can differ, not how a snapshot spelled it. Rendering, spaces and
code are not the env's dynamic state and are skipped, and so are the attributes a class names in
``safedec_scratch`` (buffers and memo caches it rewrites before it reads them, which a restore need not put
back). Two probes differ exactly where restoring a snapshot did not put the env back.

The lookahead takes its probes quickly (:func:`quick_probe`): what the walk would read, pickled by the C
pickler in one pass, every object as its class name and attributes (so an object's own ``__reduce__`` can
hide nothing). Equal bytes are equal probes; only when the bytes differ are they decoded into the walk's
probes (:func:`probe_of_quick`) to say where, or to find that only how the bytes spell it changed (a key
order, a tuple for an array). An env with something that cannot be pickled even so is walked instead.
"""

from __future__ import annotations

import collections
import io
import pickle
import re
import types
from typing import Any, Callable, Dict, List, Optional

import numpy as np

__all__ = ["probe", "differences", "quick_probe", "probe_of_quick"]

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
        if type(obj) is _Opaque:
            out[path] = ("opaque", obj.qualname)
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
        elif type(obj) is _Standin:
            out[path] = ("object", obj.qualname)
            stack.extend((f"{path}.{k}", v, depth + 1) for k, v in reversed(list(obj.attributes.items())))
        else:
            attributes = _attributes(obj)
            out[path] = ("object", type(obj).__qualname__)
            stack.extend((f"{path}.{k}", v, depth + 1) for k, v in reversed(list(attributes.items())) if k not in SKIPPED)


def _attributes(obj: Any) -> Dict[str, Any]:
    attributes = dict(getattr(obj, "__dict__", {}))
    for slot in getattr(type(obj), "__slots__", ()):
        if hasattr(obj, slot):
            attributes[slot] = getattr(obj, slot)
    for name in getattr(type(obj), "safedec_scratch", ()):
        attributes.pop(name, None)
    return attributes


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


# --- the quick probe: the same content, pickled ------------------------------------------------
class _Standin:
    """An object as the quick probe pickles it: the name of its class and the attributes the probe reads."""

    def __init__(self, qualname: str) -> None:
        self.qualname, self.attributes = qualname, {}

    def __setstate__(self, attributes: Dict[str, Any]) -> None:
        self.attributes = attributes

    def __repr__(self) -> str:  # a set's members are compared by their repr (fingerprint)
        return f"{self.qualname}({self.attributes!r})"


class _Opaque:
    def __init__(self, qualname: str) -> None:
        self.qualname = qualname

    def __repr__(self) -> str:
        return f"<{self.qualname}>"


class _ProbePickler(pickle.Pickler):
    """Pickles what ``fingerprint`` reads, and nothing it skips that could fail to pickle: every object
    but numbers, strings, containers and arrays becomes a ``_Standin`` of its attributes (not what its own
    ``__reduce__`` would keep), code and rendering objects an ``_Opaque``. The pickler's memo keeps shared
    objects shared, so the unpickled graph has the identities the probe compares."""

    def reducer_override(self, obj: Any) -> Any:
        kind = type(obj)
        how = _HOW.get(kind)
        if how is None:
            how = _HOW[kind] = _how(kind)
        if how is _PLAIN:
            return NotImplemented
        if how is _STANDIN:
            attributes = {k: v for k, v in _attributes(obj).items() if k not in SKIPPED}
            # the attributes as pickle state: the object is memoised first, so cycles through it are fine
            return _Standin, (kind.__qualname__,), attributes
        if how is _ARRAY:
            if obj.dtype.fields is None and obj.dtype != object:
                # the bytes, dtype and shape (numpy's own reduction pickles its dtype object, which costs more)
                return _array, (obj.tobytes(), obj.dtype.str, obj.shape)
            return NotImplemented
        if how is _CODE:
            # classes and functions by reference (the reconstructors of arrays and of the standins are
            # among them), except those that have none (a lambda, a local class): as the probe sees them
            return (_Opaque, (kind.__qualname__,)) if "<" in obj.__qualname__ else NotImplemented
        if how is _OPAQUE_KIND:
            return _Opaque, (kind.__qualname__,)
        return how(obj)  # a subclass of a builtin (an IntEnum, a namedtuple, a defaultdict): its plain value


_PLAIN, _STANDIN, _ARRAY, _CODE, _OPAQUE_KIND = (object() for _ in range(5))


def _how(kind: type) -> Any:
    """How ``_ProbePickler`` reduces an object of ``kind`` (decided once per type)."""
    if kind in _EXACT or kind is type(None) or issubclass(kind, (np.generic, np.dtype)):
        return _PLAIN
    if kind is np.ndarray:
        return _ARRAY
    if issubclass(kind, np.ndarray):
        return _PLAIN
    if issubclass(kind, (type, types.FunctionType, types.BuiltinFunctionType)):
        return _CODE
    if issubclass(kind, _OPAQUE) or (kind.__module__ or "").startswith(("pygame", "gymnasium.spaces", "OpenGL")):
        return _OPAQUE_KIND
    for base, rebuild in _BUILTIN_BASES:
        if issubclass(kind, base):
            return rebuild
    return _STANDIN


def _array(raw: bytes, dtype: str, shape: tuple) -> np.ndarray:
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


_EXACT = frozenset({bool, int, float, complex, str, bytes, tuple, list, dict, set, frozenset, collections.deque})
#: type -> how its objects are reduced (filled as types are met)
_HOW: Dict[type, Any] = {}
_BUILTIN_BASES = (
    (bool, lambda v: (bool, (bool(v),))),
    (int, lambda v: (int, (int(v),))),
    (float, lambda v: (float, (float(v),))),
    (str, lambda v: (str, (str(v),))),
    (bytes, lambda v: (bytes, (bytes(v),))),
    (dict, lambda v: (dict, (), None, None, iter(v.items()))),
    (collections.deque, lambda v: (collections.deque, (list(v),))),
    ((list, tuple), lambda v: (list, (list(v),))),
    ((set, frozenset), lambda v: (set, (list(v),))),
)


def quick_probe(u: Any, state: Callable[[Any], Any], observe: Optional[Callable[[Any], Any]]) -> bytes:
    """What :func:`probe` reads of ``u``, pickled in one pass of the C pickler: equal bytes mean equal
    probes (the bytes hold at least everything the probe compares), and :func:`probe_of_quick` turns
    them back into the probe when they differ. Raises if something in ``u`` cannot be pickled even so."""
    generator = getattr(u, "_np_random", None)
    parts = (
        np.asarray(state(u), dtype=np.float64),
        observe(u) if observe is not None else _ABSENT_PART,
        generator.bit_generator.state if generator is not None else _ABSENT_PART,
        u,
    )
    buffer = io.BytesIO()
    _ProbePickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(parts)
    return buffer.getvalue()


def probe_of_quick(data: bytes) -> Dict[str, Any]:
    """The probe that the env pickled in ``data`` (by :func:`quick_probe`) gives."""
    state, observation, generator, env = pickle.loads(data)
    out: Dict[str, Any] = {}
    fingerprint(state, "state", out)
    if not isinstance(observation, str) or observation != _ABSENT_PART:
        fingerprint(observation, "observation", out)
    if not isinstance(generator, str) or generator != _ABSENT_PART:
        fingerprint(generator, "env.np_random", out)
    fingerprint(env, "env", out)
    return out


_ABSENT_PART = "\0absent"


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
