"""The standing stress run of issue 14: rtamt differential, bad-input
catalogue, soak and a time-boxed fuzz of the Python-facing API.

    python -m safedec_env stress                    # the full run (10^5 pairs; hours)
    python -m safedec_env stress --pairs 2000 --max-len 400 --soak-steps 100000 --fuzz-seconds 60

Every part prints its counts (pairs, disagreements, crashes, silent garbage,
memory growth); the exit status is non-zero if any count that must be zero
is not. The rtamt differential reuses the oracle of tests/test_rtamt_oracle.py
(its formula generator, translation and documented differences), so it needs
a checkout of the repository and rtamt installed. The fuzz runs its cases in
child processes, so a crash (a signal, an abort) is counted and its input
printed instead of ending the run. CI runs a small slice (tests/test_stress.py).
"""

from __future__ import annotations

import importlib.util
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

ROOT = Path(__file__).resolve().parents[2]


def _oracle():
    path = ROOT / "tests" / "test_rtamt_oracle.py"
    if not path.exists():
        raise SystemExit(f"the rtamt differential needs the repository's {path.relative_to(ROOT)}")
    spec = importlib.util.spec_from_file_location("_safedec_rtamt_oracle", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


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


# -- command -----------------------------------------------------------------

def main(pairs: int = 100_000, max_len: int = 2_000, soak_steps: int = 1_000_000, fuzz_seconds: float = 600.0,
         seed: int = 0, out=print) -> int:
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
    out(f"stress: {'FAILED' if failures else 'ok'} in {time.time() - started:.0f} s")
    return 1 if failures else 0
