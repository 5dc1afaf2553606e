"""Issue 19 timings: monitor()/Shield() over regular polygons, Spec() over many variables, and refusing
not( nested 10^6 deep or a 100k-term U chain (seconds and message length). Run with a build to compare:
    nice python benchmarks/hardening_sizes.py after     # "before" with the base build
"""
import sys, time, warnings
import numpy as np
import safedec_env as sd
warnings.simplefilter("ignore")
which = sys.argv[1]
def t(f):
    s = time.perf_counter(); f(); return time.perf_counter() - s
polys = [8192, 32768] + ([65536, 100_000] if which == "after" else [])
for n in polys:
    a = 2 * np.pi * np.arange(n) / n
    spec = sd.Spec("in(R)", regions={"R": {"type": "polygon", "vertices": np.c_[np.cos(a), np.sin(a)].tolist()}})
    print(f"{which}: polygon {n} vertices: monitor() {t(spec.monitor):.3f} s, Shield() {t(lambda: sd.Shield(spec, n_actions=2)):.3f} s", flush=True)
for n in [32_000] + ([100_000] if which == "after" else []):
    names = [f"v{i}" for i in range(n)]
    print(f"{which}: Spec() over {n} variables {t(lambda: sd.Spec('v0 > 0', variables=names)):.3f} s", flush=True)
text = "not(" * 10**6 + "x > 0" + ")" * 10**6
def rejected():
    try:
        sd.Spec(text)
    except sd.SpecError as e:
        rejected.length = len(str(e))
print(f"{which}: not( x 10^6 rejected in {t(rejected):.3f} s, message {rejected.length} characters", flush=True)
chain = " U ".join(f"x > {i}" for i in range(100_000))
def rejected2():
    try:
        sd.Spec(chain)
    except sd.SpecError as e:
        rejected2.length = len(str(e))
print(f"{which}: 100k-term U chain rejected in {t(rejected2):.3f} s, message {rejected2.length} characters", flush=True)
