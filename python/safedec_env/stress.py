"""The standing stress run (issues 14 and 19): rtamt differential, bad-input
catalogue, soak, a time-boxed fuzz of the Python-facing API, and the
categories issue 19 found uncovered: threads on one monitor, mid-trace
copies and pickles (and damaged snapshots), the wrapper with bad arguments
and NaN observations, non-incremental specs, large polygons and many
variables.

    safedec stress                    # the full run (10^5 pairs; hours)
    safedec stress --pairs 2000 --max-len 400 --soak-steps 100000 --fuzz-seconds 60

It runs from an installed package: ``pip install 'safedec-env[stress]'``
brings rtamt, which the differential needs (its oracle is
``safedec_env.rtamt_oracle``). Every part prints its counts; the exit status
is non-zero if any count that must be zero is not. The fuzz runs its cases
in child processes, so a crash (a signal, an abort) is counted and its input
printed instead of ending the run. CI runs a small slice (tests/test_stress.py).
"""

from __future__ import annotations

import math
import os
import pickle
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import safedec_env as sd

def _oracle():
    from safedec_env import rtamt_oracle  # rtamt: the `stress` extra

    return rtamt_oracle


# -- rtamt differential ------------------------------------------------------

def differential(pairs: int, max_len: int, seed: int = 0, monitor_every: int = 10) -> dict:
    """`pairs` formula/trace draws of up to `max_len` samples: our offline
    robustness against rtamt's at every index (`pairs` counts these; draws
    with infinite samples, which our core refuses by design, are counted as
    `infinite_refused`), and every `monitor_every`-th draw the monitor's peek
    and push against our offline values on the prefixes."""
    oracle = _oracle()
    # Traces up to max_len: the oracle's finite stand-in for `inf` bounds
    # must reach past the longest trace.
    oracle.MAX_LEN = max_len
    oracle.RT_INF = max_len
    counts = {"pairs": 0, "disagreements": 0, "monitor_disagreements": 0, "crashes": 0, "infinite_refused": 0, "rtamt_nan_redrawn": 0}
    first = []
    for i in range(pairs):
        case = oracle.make_case(seed + i)
        # `[a,inf)` as next/prev shifts, exact on any length: a finite
        # stand-in bound of max_len makes rtamt's timed operators cubic.
        case.theirs = oracle.formula_rtamt(case.formula, shift=True)
        try:
            theirs_spec = oracle.rtamt_spec(case.theirs)
            ours = sd.Spec(case.ours, regions=oracle.REGIONS, variables=oracle.VARS)
        except Exception as e:  # noqa: BLE001 - counted and shown
            counts["crashes"] += 1
            first.append(f"seed {seed + i}: building the specs raised {e!r}")
            continue
        rng = random.Random((seed + i) ^ 0x5EED)
        for attempt in range(6):
            w = oracle.gen_trace(rng, with_inf=i % 4 == 3 and attempt < 5)
            try:
                theirs = oracle.rtamt_robustness(theirs_spec, w)
                break
            except oracle.RtamtNaN:
                counts["rtamt_nan_redrawn"] += 1
        else:
            continue
        if not np.all(np.isfinite(w)):
            # KNOWN_DIFFERENCES["infinite_states_refused"]: rtamt evaluates
            # infinite samples, our core refuses them with NonFiniteError.
            try:
                ours.robustness_trace(w)
                counts["disagreements"] += 1
                first.append(f"seed {seed + i}: an infinite sample was not refused")
            except sd.NonFiniteError:
                counts["infinite_refused"] += 1
            continue
        counts["pairs"] += 1
        try:
            got = ours.robustness_trace(w)
            oracle.assert_same(got, theirs, "offline")
        except AssertionError as e:
            counts["disagreements"] += 1
            first.append(f"{case.describe(w) if len(w) < 50 else case.describe()}\n{e}")
            continue
        except sd.SafeDecError as e:
            counts["crashes"] += 1
            first.append(f"seed {seed + i}: {e!r}")
            continue
        if i % monitor_every == 0 and np.all(np.isfinite(w)):
            m = ours.monitor()
            for k in range(len(w)):
                peeked = m.peek(w[k : k + 1])[0]
                pushed = m.push(w[k])
                want = ours.robustness(w[: k + 1]) if k % max(1, len(w) // 20) == 0 or k == len(w) - 1 else pushed
                if not (peeked == pushed == want):
                    counts["monitor_disagreements"] += 1
                    first.append(f"seed {seed + i} k={k}: peek {peeked} push {pushed} offline {want}: {case.ours}")
                    break
    counts["examples"] = first[:5]
    return counts


# -- bad-input catalogue -----------------------------------------------------

BOX = {"type": "box", "min": [0.0, 0.0], "max": [1.0, 1.0]}
STAR = [[math.cos(math.pi / 2 + 4 * math.pi * k / 5), math.sin(math.pi / 2 + 4 * math.pi * k / 5)] for k in range(5)]


def catalogue() -> list:
    """(name, thunk) pairs; each thunk must raise a documented error
    (SafeDecError, MemoryError, TypeError) and never crash or return."""
    spec = sd.Spec("G not in(R) and F[0,5] x > 1", regions={"R": BOX})
    m = spec.monitor()
    m.push([2.0, 2.0, 0.0])
    chain = lambda op, n: op.join(f"x > {i}" for i in range(n))  # noqa: E731
    huge = np.broadcast_to(np.zeros(3), (2**57, 3))
    bad = []
    texts = ["", "G", "x >", "x > 0 U", "((x > 0)", "x > 0)", "G[5,2] x > 0", "G[0.5,1] x > 0", "G[-1,2] x > 0",
             "G[0,1e300] x > 0", "1 < x < 2", "in(nowhere)", "q > 0", "x > nan", "x > 1e999", "G[0,3) x > 0",
             "\x00", "x > 0 \u2227 y > 0", chain(" U ", 100_000), chain(" -> ", 100_000), " + ".join(["x"] * 100_000) + " > 0",
             "(" * 100_000 + "x > 0" + ")" * 100_000, "not " * 100_000 + "x > 0", "x" * 1_000_000]
    for t in texts:
        bad.append((f"spec {t[:30]!r}", lambda t=t: sd.Spec(t, regions={"R": BOX})))
    regions = [{"type": "polygon", "vertices": STAR}, {"type": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]},
               {"type": "polygon", "vertices": [[0, 0], [1, 0]]}, {"type": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]},
               {"type": "polygon", "vertices": [[0, 0], [2, 0], [1, 0], [1, 1]]}, {"type": "box", "min": [1, 1], "max": [0, 0]},
               {"type": "circle", "center": [0, 0], "radius": -1}, {"type": "circle", "center": [math.nan, 0], "radius": 1},
               {"type": "circle", "center": [1e300, 0], "radius": 1}, {"type": "hexagon"}, {"type": "box", "min": [0]}, "box", None]
    for r in regions:
        bad.append((f"region {str(r)[:40]}", lambda r=r: sd.Spec("in(R)", regions={"R": r})))
    states = [[math.nan, 0, 0], [math.inf, 0, 0], [0, 0], [0, 0, 0, 0], np.array([1 + 1j, 0, 0]),
              np.array(["2020-01-01"] * 3, dtype="datetime64[D]"), np.array(["1", "2", "3"]), "abc", None]
    for s in states:
        bad.append((f"push {str(s)[:30]}", lambda s=s: m.copy().push(s)))
        bad.append((f"peek {str(s)[:30]}", lambda s=s: m.peek(s)))
        bad.append((f"robustness {str(s)[:30]}", lambda s=s: spec.robustness(s)))
    bad += [("peek huge broadcast", lambda: m.peek(huge)), ("robustness huge broadcast", lambda: spec.robustness(huge)),
            ("peek_sequences empty horizon", lambda: m.peek_sequences(np.zeros((2, 0, 3)))),
            ("robustness empty trace", lambda: spec.robustness(np.zeros((0, 3)))),
            ("robustness of an empty monitor", lambda: spec.monitor().robustness()),
            ("history not kept", lambda: m.history()),
            ("damaged snapshot", lambda: sd._core._monitor_from_snapshot(spec, np.array([1.0, 5.0]), None)),
            ("named spec unknown", lambda: sd.named_spec("nope", {"R": BOX})),
            ("named spec bad role", lambda: sd.named_spec("avoid", {"R": BOX}, hazards=["R"])),
            ("decode NaN logits", lambda: sd.decode([math.nan, 0.0], [1.0, 1.0], mode="hcd")),
            ("decode length mismatch", lambda: sd.decode([0.0, 0.0], [1.0], mode="hcd")),
            ("decode unknown mode", lambda: sd.decode([0.0, 0.0], [1.0, 1.0], mode="nope")),
            ("rcd complex", lambda: sd.rcd(np.array([1j, 0]), [1.0, 1.0]))]
    return bad


def run_catalogue() -> dict:
    counts = {"inputs": 0, "clear_errors": 0, "silent_garbage": 0, "crashes": 0}
    examples = []
    for name, thunk in catalogue():
        counts["inputs"] += 1
        try:
            result = thunk()
        except (sd.SafeDecError, MemoryError, TypeError):
            counts["clear_errors"] += 1
        except Exception as e:  # noqa: BLE001 - some other exception type is a defect
            counts["crashes"] += 1
            examples.append(f"{name}: {type(e).__name__}: {e}")
        except BaseException as e:  # PanicException and friends
            counts["crashes"] += 1
            examples.append(f"{name}: {type(e).__name__}: {e}")
        else:
            counts["silent_garbage"] += 1
            examples.append(f"{name}: returned {str(result)[:60]}")
    counts["examples"] = examples[:10]
    return counts


# -- soak --------------------------------------------------------------------

def _rss_kib() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)
    except OSError:  # not Linux: the peak is the best there is
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

def soak(steps: int, seed: int = 0) -> dict:
    """`steps` pushes (each with a 6-candidate peek) on incremental paper
    specs; the memory the monitors store and the process's RSS must not
    grow with the trace."""
    regions = {f"R{i}": {"type": "circle", "center": [3.0 * (i % 4), 3.0 * (i // 4)], "radius": 0.6} for i in range(8)}
    specs = [sd.named_spec("avoid", regions), sd.named_spec("no_return", regions, region="R0"),
             sd.Spec("G (in(R0) -> F[0,20] not in(R0))", regions=regions), sd.Spec("(x > -100) U[60,70] (X y > 100)")]
    monitors = [s.monitor() for s in specs]
    rng = np.random.default_rng(seed)
    pose = np.zeros(3)
    stored_at, rss_at = {}, {}
    checkpoints = {steps // 10, steps - 1}
    bad = 0
    for k in range(steps):
        pose = pose + rng.normal(scale=0.1, size=3)
        candidates = pose + rng.normal(scale=0.1, size=(6, 3))
        for mon in monitors:
            values = mon.peek(candidates)
            v = mon.push(pose)
            if not (np.all(~np.isnan(values)) and not math.isnan(v)):
                bad += 1
        if k in checkpoints:
            stored_at[k] = sum(m.stored_values for m in monitors)
            rss_at[k] = _rss_kib()
    first, last = min(checkpoints), max(checkpoints)
    for m in monitors:
        m.reset()
    return {"steps": steps, "monitors": len(monitors), "nan_values": bad,
            "stored_values_growth": stored_at[last] - stored_at[first],
            "rss_growth_kib": rss_at[last] - rss_at[first],
            "stored_after_reset": sum(m.stored_values for m in monitors)}


# -- fuzz --------------------------------------------------------------------

TOKENS = ["x", "y", "theta", "0", "1.5", "-2", "1e308", "inf", "G", "F", "H", "O", "X", "Y", "U", "W", "S", "not", "and",
          "or", "->", "<->", "(", ")", "[", "]", ",", "[0,5]", "[2,inf)", ">", "<", ">=", "+", "-", "*", "/", "abs(", "dist(R)",
          "in(R)", "in(P)", "true", "false", " "]


def fuzz_case(rng: random.Random, decode: bool = True) -> None:
    """One random use of the API (with `decode`, of the decoding functions
    too); raises only documented errors."""
    text = " ".join(rng.choice(TOKENS) for _ in range(rng.randint(1, 30)))
    if rng.random() < 0.3:
        text = rng.choice(["G ", "F[0,3] ", "not "]) + "(x > 0 U[0,80] (X y > 0))"
    verts = [[rng.uniform(-3, 3), rng.uniform(-3, 3)] for _ in range(rng.randint(0, 7))]
    if rng.random() < 0.2:
        verts = [[v * 10.0 ** rng.randint(-300, 300) for v in p] for p in verts]
    regions = {"R": {"type": "circle", "center": [rng.uniform(-2, 2), 0.0], "radius": rng.choice([1.0, 0.0, 1e-300, 1e300])},
               "P": {"type": "polygon", "vertices": verts}}
    spec = sd.Spec(text, regions=regions)
    numbers = [0.0, -0.0, 1.0, -1.0, 1e308, -1e308, 5e-324, math.nan, math.inf]
    pick = lambda: rng.choice(numbers) if rng.random() < 0.2 else rng.uniform(-5, 5)  # noqa: E731
    n = rng.randint(0, 120)
    trace = np.array([[pick() for _ in range(3)] for _ in range(n)]).reshape(n, 3)
    try:
        spec.robustness_trace(trace)
    except sd.SafeDecError:
        pass
    m = spec.monitor()
    for state in trace:
        try:
            m.peek(np.array([[pick() for _ in range(3)] for _ in range(rng.randint(0, 4))]).reshape(-1, 3))
            m.push(state)
        except sd.SafeDecError:
            pass
    pickle.loads(pickle.dumps(m))
    if not decode:
        return
    logits = [pick() for _ in range(rng.randint(0, 6))]
    r = [pick() for _ in range(len(logits) + rng.choice([0, 0, 0, 1]))]
    for call in (lambda: sd.hcd(logits, r, margin=pick()), lambda: sd.rcd(logits, r, alpha=pick(), beta=pick()),
                 lambda: sd.softmax(logits), lambda: sd.decode(logits, r, mode=rng.choice(["hcd", "rcd", "unconstrained", "x"]))):
        try:
            out = call()
            values = np.asarray(getattr(out, "probs", out), dtype=float)
            if np.any(np.isnan(values)):
                raise AssertionError(f"NaN result for logits={logits} r={r}")
        except sd.SafeDecError:
            pass


def _fuzz_child(seed: int, deadline: float, progress: str, findings: str) -> None:
    """Runs cases until `deadline`; `progress` holds the running case's seed
    (so a crash names it), `findings` gets one line per undocumented
    exception (the child goes on: only a crash ends it)."""
    rng = random.Random(seed)
    k = 0
    while time.time() < deadline:
        case_seed = rng.randrange(2**63)
        with open(progress, "w") as f:
            f.write(str(case_seed))
        try:
            fuzz_case(random.Random(case_seed))
        except (sd.SafeDecError, MemoryError, TypeError):
            pass
        except BaseException as e:  # noqa: BLE001 - PanicException derives from BaseException
            with open(findings, "a") as f:
                f.write(f"{case_seed}\t{type(e).__name__}: {str(e).splitlines()[0][:100] if str(e) else ''}\n")
        k += 1
    with open(progress, "w") as f:
        f.write(f"done {k}")


def fuzz(seconds: float, seed: int = 0) -> dict:
    """Fuzz cases in child processes for `seconds`. A child that dies (a
    signal, an abort) is a crash, counted with the running case's seed, and a
    new child goes on; undocumented exceptions are counted (distinct messages
    shown with one seed each). Replay a case: `fuzz_case(random.Random(seed))`."""
    import tempfile

    deadline = time.time() + seconds
    counts = {"cases": 0, "crashes": 0, "undocumented_exceptions": 0}
    examples, seen = [], {}
    child = 0
    with tempfile.TemporaryDirectory() as tmp:
        findings = os.path.join(tmp, "findings")
        while time.time() < deadline:
            progress = os.path.join(tmp, f"p{child}")
            code = (f"import sys; sys.path[:0] = {sys.path[:3]!r}; from safedec_env.stress import _fuzz_child; "
                    f"_fuzz_child({seed * 1000 + child}, {deadline}, {progress!r}, {findings!r})")
            proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=seconds + 120)
            child += 1
            last = Path(progress).read_text() if os.path.exists(progress) else ""
            if proc.returncode == 0 and last.startswith("done"):
                counts["cases"] += int(last.split()[1])
                continue
            counts["cases"] += 1
            counts["crashes"] += 1
            examples.append(f"crash: case seed {last} (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
        if os.path.exists(findings):
            for line in Path(findings).read_text().splitlines():
                case_seed, message = line.split("\t", 1)
                counts["undocumented_exceptions"] += 1
                first_seed, n = seen.get(message, (case_seed, 0))
                seen[message] = (first_seed, n + 1)
    counts["children"] = child
    examples += [f"{n} x undocumented {m} (e.g. case seed {s})" for m, (s, n) in seen.items()]
    counts["examples"] = examples[:10]
    return counts


# -- threads -----------------------------------------------------------------

THREAD_SPECS = ("G (x > 0 -> F[0,20] y > 0)", "G not in(R) and F[0,30] x > 2", "(x > -3) U[5,60] (y > 2)")


def threads(n_threads: int = 8, steps: int = 300, seed: int = 0) -> dict:
    """`n_threads` threads peek at one shared monitor while the main thread
    pushes a trace into it: every peek must be the sequential monitor's peek
    at some prefix, and each thread's prefixes never go back. Then the
    threads push copies of the monitor concurrently: each copy must end as
    the sequential run does."""
    import threading

    counts = {"threads": n_threads, "peeks": 0, "mismatches": 0, "went_back": 0, "copies_pushed": 0, "copy_mismatches": 0}
    rng = np.random.default_rng(seed)
    for text in THREAD_SPECS:
        spec = sd.Spec(text, regions={"R": BOX})
        trace = rng.normal(scale=2.0, size=(steps, 3))
        candidates = rng.normal(scale=2.0, size=(6, 3))
        sequential = spec.monitor()
        expected = {}
        for k in range(steps + 1):
            expected.setdefault(tuple(sequential.peek(candidates).tolist()), []).append(k)
            if k < steps:
                sequential.push(trace[k])
        shared = spec.monitor()
        results = [[] for _ in range(n_threads)]
        done = threading.Event()

        def peeker(out):
            while not done.is_set():
                out.append(tuple(shared.peek(candidates).tolist()))

        workers = [threading.Thread(target=peeker, args=(results[i],)) for i in range(n_threads)]
        for w in workers:
            w.start()
        for state in trace:
            shared.push(state)
        done.set()
        for w in workers:
            w.join()
        for out in results:
            last = 0  # the prefix length a thread saw last: pushes only add samples
            for values in out:
                counts["peeks"] += 1
                later = [k for k in expected.get(values, []) if k >= last]
                if values not in expected:
                    counts["mismatches"] += 1
                elif not later:
                    counts["went_back"] += 1
                else:
                    last = min(later)
        want = sequential.robustness()
        halfway = spec.monitor()
        for state in trace[: steps // 2]:
            halfway.push(state)
        copies = [halfway.copy() for _ in range(n_threads)]

        def finish(m):
            for state in trace[steps // 2 :]:
                m.push(state)

        workers = [threading.Thread(target=finish, args=(c,)) for c in copies]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        counts["copies_pushed"] += len(copies)
        counts["copy_mismatches"] += sum(1 for c in copies if c.robustness() != want)
    return counts


# -- copies, pickles and snapshots -------------------------------------------

def copies(specs: int = 40, steps: int = 120, seed: int = 0) -> dict:
    """Random specs (the oracle's generator when rtamt is installed, else a
    fixed list): at a random point of a trace the monitor is copied,
    deep-copied and pickled; each continues the trace and must give the
    original's values bit for bit. A NaN written into any position of the
    pickled state must be refused."""
    import copy as copy_module

    counts = {"specs": 0, "copies": 0, "mismatches": 0, "nan_positions": 0, "nan_accepted": 0}
    rng = random.Random(seed)
    try:
        oracle = _oracle()
        texts = [(oracle.make_case(seed + i).ours, oracle.REGIONS, oracle.VARS) for i in range(specs)]
    except ImportError:
        texts = [(t, {"R": BOX}, ("x", "y", "theta")) for t in THREAD_SPECS * (specs // len(THREAD_SPECS) + 1)][:specs]
    examples = []
    for text, regions, variables in texts:
        spec = sd.Spec(text, regions=regions, variables=variables)
        counts["specs"] += 1
        trace = np.random.default_rng(rng.randrange(2**32)).normal(scale=2.0, size=(steps, len(variables)))
        original = spec.monitor()
        cut = rng.randrange(steps)
        for state in trace[:cut]:
            original.push(state)
        twins = [original.copy(), copy_module.copy(original), copy_module.deepcopy(original), pickle.loads(pickle.dumps(original))]
        restore, (pickled_spec, snapshot, history) = original.__reduce__()
        for i in range(len(snapshot)):
            damaged = np.array(snapshot, dtype=float)
            damaged[i] = math.nan
            counts["nan_positions"] += 1
            try:
                restore(pickled_spec, damaged, history)
                counts["nan_accepted"] += 1
                examples.append(f"NaN at position {i} of {text!r}'s snapshot after {cut} pushes was accepted")
            except sd.SafeDecError:
                pass
        want = [original.push(state) for state in trace[cut:]]
        for twin in twins:
            counts["copies"] += 1
            got = [twin.push(state) for state in trace[cut:]]
            if [v.hex() for v in got] != [v.hex() for v in want]:
                counts["mismatches"] += 1
                examples.append(f"a copy of {text!r} after {cut} pushes continued differently")
    counts["examples"] = examples[:5]
    return counts


# -- the wrapper -------------------------------------------------------------

CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")
CARTPOLE_SPEC = "G (abs(x) < 1.0 and abs(theta) < 0.15)"


def _cartpole_step(state, action):
    """A crude CartPole model (the shield only needs a prediction)."""
    x, v, theta, w = state
    push = 1.0 if action == 1 else -1.0
    return np.array([x + 0.02 * v, v + 0.2 * push, theta + 0.02 * w, w - 0.3 * push])


def _wrapped(**options):
    import gymnasium as gym

    kwargs = dict(spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics=_cartpole_step, state_fn="obs", mode="hcd")
    kwargs.update(options)
    return sd.SafeDecWrapper(gym.make("CartPole-v1"), **kwargs)


BAD_WRAPPER_ARGUMENTS = [
    {"horizon": 2.9}, {"horizon": -1}, {"horizon": 0}, {"horizon": "2"}, {"fallback": 0.9}, {"fallback": -1},
    {"fallback": 7}, {"mode": "nope"}, {"mode": None}, {"alpha": math.nan}, {"beta": math.nan}, {"margin": math.nan},
    {"margin": math.inf}, {"spec": "G (bogus > 0)"}, {"spec": "G ("}, {"variables": ("x", "y")},
    {"variables": ("x", "x", "theta", "w")}, {"dynamics": 3}, {"state_fn": "nope"}, {"no_such_option": 1},
    {"mode": "filter", "fallback": 2}, {"mode": "rcd", "beta": -math.inf},
]


def wrapper(episodes: int = 3, nan_at: int = 5, seed: int = 0) -> dict:
    """The wrapper on CartPole: every bad argument is refused with a
    documented error (at construction, reset or the first step), never
    accepted; an observation with NaN is refused at the step that brings
    it, and afterwards the wrapper either refuses to step until `reset()`
    or stays in step with the env (its shield holds one state per step)."""
    import gymnasium as gym

    counts = {"bad_arguments": 0, "refused": 0, "accepted": 0, "crashes": 0,
              "nan_observations": 0, "nan_refused": 0, "nan_accepted": 0, "refused_until_reset": 0, "out_of_step": 0}
    examples = []
    for options in BAD_WRAPPER_ARGUMENTS:
        counts["bad_arguments"] += 1
        try:
            env = _wrapped(**options)
            env.reset(seed=seed)
            env.step(0)
        except (sd.SafeDecError, TypeError, ValueError):
            counts["refused"] += 1
        except Exception as e:  # noqa: BLE001 - another type is a defect
            counts["crashes"] += 1
            examples.append(f"{options}: {type(e).__name__}: {e}")
        else:
            counts["accepted"] += 1
            examples.append(f"{options}: accepted")

    class NaNAt(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.count += 1
            if self.count == nan_at:
                obs = np.array(obs, dtype=float)
                obs[2] = math.nan
            return obs, reward, terminated, truncated, info

        def reset(self, **kwargs):
            self.count = 0
            return self.env.reset(**kwargs)

    for episode in range(episodes):
        env = sd.SafeDecWrapper(NaNAt(gym.make("CartPole-v1")), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS,
                                dynamics=_cartpole_step, state_fn="obs", mode="hcd")
        env.reset(seed=seed + episode)
        inner = env.env
        for call in range(1, 2 * nan_at + 1):
            try:
                _, _, terminated, truncated, _ = env.step(call % 2)
                stepped = True
            except sd.SafeDecError:
                stepped = False
            except gym.error.ResetNeeded:  # refusing every step until reset(), saying so
                counts["refused_until_reset"] += 1
                stepped = False
            if call == nan_at:
                counts["nan_observations"] += 1
                counts["nan_accepted" if stepped else "nan_refused"] += 1
                if stepped:
                    examples.append(f"episode {episode}: the NaN observation at step {nan_at} was accepted")
            if not stepped:
                continue  # refusing every step until reset() is one of the two allowed outcomes
            # the other: in step with the env, one state per env step plus the reset's
            if len(env.shield) != inner.count + 1:
                counts["out_of_step"] += 1
                examples.append(f"episode {episode}: after {inner.count} env steps the shield holds {len(env.shield)} states")
                break
            if terminated or truncated:
                break
    counts["examples"] = examples[:10]
    return counts


# -- non-incremental specs ---------------------------------------------------

LINEAR_SPECS = ("F G x > 0", "G (x > 0 -> F y > 0)", "G (x > 0 -> F[0,1000000000000] y > 10)", "(F x > 0) U (y > 0)")


def linear_specs(steps: int = 400, seed: int = 0) -> dict:
    """Specs the monitor runs in linear time per step: each is reported not
    incremental, warned about once (a `LinearCostWarning` naming a rewrite
    the monitor runs incrementally) across `monitor()` and `Shield`, and
    still gives the offline values."""
    import warnings

    counts = {"specs": 0, "called_incremental": 0, "warnings": 0, "bad_rewrites": 0, "mismatches": 0}
    rng = np.random.default_rng(seed)
    examples = []
    for text in LINEAR_SPECS:
        counts["specs"] += 1
        spec = sd.Spec(text)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            m = spec.monitor()
            spec.monitor()
            sd.Shield(spec, n_actions=2)
        given = [w for w in caught if issubclass(w.category, sd.LinearCostWarning)]
        counts["warnings"] += len(given)
        if len(given) != 1:
            examples.append(f"{text}: {len(given)} warnings")
        if m.is_incremental:
            counts["called_incremental"] += 1
        rewrite = (spec.linear_cost() or {}).get("rewrite")
        if rewrite is None or not sd.Spec(rewrite).monitor().is_incremental:
            counts["bad_rewrites"] += 1
            examples.append(f"{text}: rewrite {rewrite!r}")
        trace = rng.normal(size=(steps, 3))
        for k, state in enumerate(trace):
            v = m.push(state)
            if k % 50 == 49 and v != spec.robustness(trace[: k + 1]):
                counts["mismatches"] += 1
    counts["examples"] = examples[:5]
    return counts


# -- sizes -------------------------------------------------------------------

def sizes(max_vertices: int = 1 << 16, max_variables: int = 100_000) -> dict:
    """Regular polygons of up to `max_vertices` vertices (each size twice
    the last) and specs of up to `max_variables` variables: `Spec()`,
    `monitor()`, `Shield()` and a push/peek give the values computed here
    independently. The seconds each size took are printed (work linear in
    the size doubles them; the tests count it)."""
    counts = {"polygons": 0, "largest_polygon": 0, "variable_specs": 0, "most_variables": 0, "mismatches": 0}
    timings = []
    n = 1024
    while n <= max_vertices:
        start = time.perf_counter()
        angles = 2 * np.pi * np.arange(n) / n
        spec = sd.Spec("G in(R)", regions={"R": {"type": "polygon", "vertices": np.c_[np.cos(angles), np.sin(angles)].tolist()}})
        m = spec.monitor()
        sd.Shield(spec, n_actions=2)
        # at the centre the distance to the boundary is the inradius, cos(pi/n)
        value = m.push([0.0, 0.0, 0.0])
        if abs(value - math.cos(math.pi / n)) > 1e-12:
            counts["mismatches"] += 1
        counts["polygons"] += 1
        counts["largest_polygon"] = n
        timings.append(f"{n} vertices {time.perf_counter() - start:.3f} s")
        n *= 2
    for n in sorted({min(n, max_variables) for n in (1000, 4000, 16_000, 64_000, max_variables)}):
        start = time.perf_counter()
        names = [f"v{i}" for i in range(n)]
        spec = sd.Spec(f"G (v0 > 0 and v{n - 1} < 5)", variables=names)
        m = spec.monitor()
        state = np.linspace(1.0, 2.0, n)
        first = min(state[0], 5 - state[-1])
        # before any push, a zero state alone: v0 > 0 has robustness 0 there
        if m.peek(np.zeros((1, n)))[0] != min(first, 0.0) or m.push(state) != first:
            counts["mismatches"] += 1
        counts["variable_specs"] += 1
        counts["most_variables"] = n
        timings.append(f"{n} variables {time.perf_counter() - start:.3f} s")
    counts["examples"] = timings
    return counts


# -- command -----------------------------------------------------------------

def main(pairs: int = 100_000, max_len: int = 2_000, soak_steps: int = 1_000_000, fuzz_seconds: float = 600.0,
         seed: int = 0, out=print, max_vertices: int = 1 << 16, max_variables: int = 100_000) -> int:
    import warnings

    with warnings.catch_warnings():
        # random specs are often linear: the warning is the non-incremental category's to count
        warnings.filterwarnings("ignore", category=sd.LinearCostWarning)
        return _run(pairs, max_len, soak_steps, fuzz_seconds, seed, out, max_vertices, max_variables)


def _run(pairs, max_len, soak_steps, fuzz_seconds, seed, out, max_vertices, max_variables) -> int:
    started = time.time()
    failures = 0

    def report(title: str, counts: dict, must_be_zero: tuple) -> None:
        nonlocal failures
        examples = counts.pop("examples", [])
        out(f"{title}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        for e in examples:
            out("  " + e.replace("\n", "\n  "))
        failures += sum(1 for k in must_be_zero if counts.get(k, 0) != 0)

    report(f"rtamt differential (traces up to {max_len})", differential(pairs, max_len, seed),
           ("disagreements", "monitor_disagreements", "crashes"))
    report("bad-input catalogue", run_catalogue(), ("silent_garbage", "crashes"))
    soaked = soak(soak_steps, seed)
    # RSS is the process's (allocator caches included): a bounded monitor
    # shows no growth beyond noise, an unbounded one megabytes.
    report("soak", soaked, ("nan_values", "stored_after_reset"))
    if soaked["stored_values_growth"] > 1000:
        failures += 1
    report(f"fuzz ({fuzz_seconds:g} s)", fuzz(fuzz_seconds, seed), ("crashes", "undocumented_exceptions"))
    report("threads", threads(seed=seed), ("mismatches", "went_back", "copy_mismatches"))
    report("copies and pickles", copies(seed=seed), ("mismatches", "nan_accepted"))
    report("wrapper", wrapper(seed=seed), ("accepted", "crashes", "nan_accepted", "out_of_step"))
    report("non-incremental specs", linear_specs(seed=seed), ("called_incremental", "bad_rewrites", "mismatches"))
    report("sizes", sizes(max_vertices, max_variables), ("mismatches",))
    out(f"stress: {'FAILED' if failures else 'ok'} in {time.time() - started:.0f} s")
    return 1 if failures else 0
