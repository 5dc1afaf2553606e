"""The quick probe (one pickling pass) is the walk's probe: decoded, it equals ``probe`` on envs and on
object graphs with everything the walk distinguishes; a restore that misses state is caught through it
with the walk's message; what cannot be pickled falls back to the walk."""

from __future__ import annotations

import collections
import enum

import gymnasium as gym
import numpy as np
import pytest

from safedec_env.dynamics import IncompleteSnapshotError, SimulationLookahead
from safedec_env.restore_check import differences, probe, probe_of_quick, quick_probe


class Colour(enum.IntEnum):
    RED = 1
    BLUE = 2


Point = collections.namedtuple("Point", "x y")


class Slotted:
    __slots__ = ("a", "b")

    def __init__(self):
        self.a, self.b = 1.5, [1, 2]


class Node:
    def __init__(self, value, nxt=None):
        self.value, self.next = value, nxt


class World:
    """An env-like object with what the walk treats specially."""

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        self._np_random = rng
        shared = Node(3)
        ring = Node(1)
        ring.next = Node(2, ring)  # a cycle
        self.things = [shared, shared, ring]
        self.by_name = {"a": shared, "spec": "skipped", 3: (1, 2.0, np.float32(0.5))}
        self.small = np.arange(6, dtype=np.int64).reshape(2, 3)
        self.big = rng.normal(size=100)
        self.flags = np.array([True, False])
        self.mixed = np.array([Node(7), None], dtype=object)
        self.tags = {"x", "y"}
        self.colour = Colour.BLUE
        self.point = Point(1, 2)
        self.counts = collections.defaultdict(lambda: 0, {"k": 2})
        self.queue = collections.deque([1, 2, 3], maxlen=5)
        self.slotted = Slotted()
        self.callback = lambda: None
        self.kind = Node
        self.maths = np.sqrt
        self.local = type("Local", (), {"v": 1})()
        self.state = np.array([0.1, -0.2, 0.3])


def _state(u):
    return u.state


def test_the_decoded_quick_probe_is_the_walks_probe():
    worlds = [World(0), World(1)]
    env = gym.make("CartPole-v1")
    env.reset(seed=2)
    for u, state in [(w, _state) for w in worlds] + [(env.unwrapped, lambda e: np.array(e.state))]:
        walked = probe(u, state, None)
        assert probe_of_quick(quick_probe(u, state, None)) == walked
        assert probe_of_quick(quick_probe(u, state, lambda e: e.state * 2)) == probe(u, state, lambda e: e.state * 2)
    assert quick_probe(worlds[0], _state, None) != quick_probe(worlds[1], _state, None)


@pytest.mark.parametrize("change, where", [
    (lambda w: setattr(w.things[0], "value", 4), "env.things[0].value"),
    (lambda w: w.things.__setitem__(1, Node(3)), "env.things[1]"),  # equal, but no longer shared
    (lambda w: w.big.__setitem__(5, 0.0), "env.big"),
    (lambda w: w.tags.add("z"), "env.tags"),
    (lambda w: setattr(w.slotted, "a", 2.5), "env.slotted.a"),
    (lambda w: w.counts.__setitem__("k", 3), "env.counts['k']"),
    (lambda w: w._np_random.random(), "env.np_random"),
    (lambda w: setattr(w, "colour", Colour.RED), "env.colour"),
])
def test_a_change_shows_in_the_bytes_and_in_the_decoded_differences(change, where):
    w = World()
    before = quick_probe(w, _state, None)
    walked = probe(w, _state, None)
    change(w)
    after = quick_probe(w, _state, None)
    assert after != before
    quick = differences(probe_of_quick(before), probe_of_quick(after))
    assert quick == differences(walked, probe(w, _state, None))
    assert any(f"`{where}" in line for line in quick), quick


def test_only_how_the_bytes_spell_it_is_no_difference():
    w = World()
    before = quick_probe(w, _state, None)
    w.state = (0.1, -0.2, 0.3)  # a tuple where the env had an array: the same state
    w.by_name = {3: w.by_name[3], "a": w.by_name["a"], "spec": "skipped"}  # another key order
    after = quick_probe(w, _state, None)
    assert after != before and differences(probe_of_quick(before), probe_of_quick(after)) == []


class Counter:
    """A toy env whose snapshot forgets one attribute."""

    def __init__(self, deep=0):
        self.action_space = gym.spaces.Discrete(2)
        self.position, self.ticks = 0.0, 0
        self.chain = None
        for k in range(deep):  # deeper than the pickler recurses: the walk stops at its depth
            self.chain = Node(k, self.chain)

    def step(self, a):
        self.position += 1.0 if a else -1.0
        self.ticks += 1

    def safedec_snapshot(self):
        return self.position

    def safedec_restore(self, snap):
        self.position = snap

    def safedec_state(self):
        return np.array([self.position])


@pytest.mark.parametrize("deep", [0, 5000])
def test_a_forgotten_attribute_is_named_by_the_quick_probe_and_by_the_walk(deep):
    model = SimulationLookahead(Counter(deep))
    with pytest.raises(IncompleteSnapshotError, match=r"`env\.ticks` was 0, is 2"):
        model.check_restore()
    assert model._quick is (deep == 0)  # a chain too deep to pickle: the walk, from then on


class Buffered(Counter):
    """A toy env with a scratch buffer that each step writes before it reads it (its snapshot leaves it out)."""

    def __init__(self, deep=0):
        super().__init__(deep)
        self.buffer = np.zeros(3)

    def step(self, a):
        self.buffer[:] = self.position + (1.0 if a else -1.0)  # written, then read
        self.position = float(self.buffer[0])

    def safedec_snapshot(self):
        return self.position


class DeclaredBuffer(Buffered):
    safedec_scratch = ("buffer",)


@pytest.mark.parametrize("deep", [0, 5000])
def test_declared_scratch_is_not_compared_and_the_rest_still_is(deep):
    with pytest.raises(IncompleteSnapshotError, match=r"`env\.buffer"):
        SimulationLookahead(Buffered(deep)).check_restore()
    SimulationLookahead(DeclaredBuffer(deep)).check_restore()  # the same env, its buffer declared: nothing missed
    wrong = DeclaredBuffer(deep)
    wrong.position = 2.0
    wrong.safedec_restore = lambda snap: setattr(wrong, "position", snap + 0.5)  # a wrong restore: still caught
    with pytest.raises(IncompleteSnapshotError, match=r"`(env\.position|state\[0\])"):
        SimulationLookahead(wrong).check_restore()
