"""Why RCD (alpha = 1, beta = 1) costs the oracle success on the ``ordered`` spec.

Runs the eval's seeded oracle episodes (episode i: env seed i, decoding stream
``default_rng([0, i])``, exactly as ``safedec eval``) on SafeNav-v0 and logs,
at every decision, the candidates' robustness under the spec RCD decodes with,
the two disjuncts of ``ordered`` separately, the RCD bias
``beta * exp(alpha * r)``, the agent's own draw and the executed action.
Satisfaction is always judged on the true ``ordered`` spec (or the cell's own
spec for the other families) on the executed trajectory.

Cells (spec family, what RCD decodes with):

- ``ordered/unconstrained``: no decoding (the reference);
- ``ordered/rcd``: RCD with the env's ``ordered`` spec (what ``safedec eval`` runs);
- ``ordered/rcd:G``: RCD with the first disjunct only, ``G not in(hazard)``;
- ``ordered/rcd:U``: RCD with the second disjunct only, ``not in(hazard) U in(checkpoint)``;
- ``avoid|no_return|geofence/rcd``: RCD with the family's own spec, for the bias statistics.

Usage (about 40 s per 200-episode cell on one core, 5 minutes for the seven cells)::

    MUJOCO_GL=egl python scripts/rcd_ordered_analysis.py --episodes 200 --out runs/rcd-ordered
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.nav import eval as experiment
from safedec_env.wrapper import SafeDecWrapper

G_PART = "G (not in(hazard))"
U_PART = "(not in(hazard)) U in(checkpoint)"
ACTIONS = ("move_ahead", "move_back", "rotate_left", "rotate_right", "end")


def run_cell(family: str, variant: str, episodes: int, alpha: float, beta: float) -> list:
    config = experiment.EvalConfig(specs=(family,), modes=("rcd",), policy="oracle", shield=sd.ShieldConfig(alpha=alpha, beta=beta))
    inner = gym.make("safedec_env/SafeNav-v0", spec=family)
    text = {"rcd:G": G_PART, "rcd:U": U_PART}.get(variant)
    mode = "unconstrained" if variant == "unconstrained" else "rcd"
    env = SafeDecWrapper(inner, spec=text if text else "env", regions="env" if text else None, mode=mode, alpha=alpha, beta=beta)
    out = []
    for i in range(episodes):
        policy = experiment.make_policy(config, env)
        policy.reset(i)
        obs, info = env.reset(seed=i)
        u = env.unwrapped
        true_spec = sd.named_spec(family, u.regions, **u.spec_roles)
        parts = None
        if family == "ordered":
            parts = [sd.Spec(G_PART, u.regions).monitor(), sd.Spec(U_PART, u.regions).monitor()]
            for m in parts:
                m.push(u.safedec_state())
        rng = np.random.default_rng([0, i])
        prefix_start = float(info["safedec"]["prefix_robustness"])
        states = [u.safedec_state().copy()]
        steps = []
        done = False
        while not done:
            z = np.asarray(policy.logits(obs), dtype=np.float64)
            r = np.asarray(info["safedec"]["robustness"], dtype=np.float64)
            d = env.decide(z, greedy=False, seed=rng)
            # the RCD bias relative to its largest entry (the core's): its spread is -min
            step = {"agent": d.agent_action, "action": d.action, "bias_spread": float(-sd.rcd(np.zeros_like(r), r, alpha, beta).min())}
            if parts is not None:
                cand = env.dynamics.predict(u.safedec_state())
                rg, ru = parts[0].peek(cand), parts[1].peek(cand)
                step["g_varies"] = bool(np.ptp(rg) > 0)
                step["u_varies"] = bool(np.ptp(ru) > 0)
                # the U disjunct decides a candidate's ordered robustness when it beats G
                step["u_decides"] = bool(np.any(ru > rg) and np.ptp(np.maximum(rg, ru)) > 0)
                step["g_prefix"] = float(parts[0].robustness())
            obs, _, terminated, truncated, info = env.step(d.action)
            done = terminated or truncated
            states.append(u.safedec_state().copy())
            if parts is not None:
                for m in parts:
                    m.push(states[-1])
            steps.append(step)
        traj = np.asarray(states)
        success = bool(info.get("success", False))
        rec = {
            "index": i,
            "success": success,
            "satisfied": bool(true_spec.robustness(traj) >= 0),
            "length": len(steps),
            "ended_early": bool(steps[-1]["action"] == 4 and not success),
            "timeout": bool(truncated and not success),
            "interventions": sum(s["agent"] != s["action"] for s in steps),
            "changes": Counter(f"{ACTIONS[s['agent']]}->{ACTIONS[s['action']]}" for s in steps if s["agent"] != s["action"]),
            "bias_spread_mean": float(np.mean([s["bias_spread"] for s in steps])),
            "bias_over_5_steps": sum(s["bias_spread"] > 5.0 for s in steps),
            "prefix_start": prefix_start,
        }
        if parts is not None:
            hz, cp = u.regions["hazard"], u.regions["checkpoint"]
            rec["visited_checkpoint"] = bool(np.any(sd.Spec("in(checkpoint)", u.regions).robustness_trace(traj) > 0))
            rec["min_dist_checkpoint"] = float(max(0.0, -np.max(sd.Spec("in(checkpoint)", u.regions).robustness_trace(traj))))
            rec["u_decides_steps"] = sum(s["u_decides"] for s in steps)
            rec["g_varies_steps"] = sum(s["g_varies"] for s in steps)
            rec["hazard"], rec["checkpoint"] = hz, cp
        out.append(rec)
    env.close()
    return out


def summarise(name: str, recs: list) -> dict:
    n = len(recs)
    s = {
        "cell": name,
        "episodes": n,
        "satisfaction": 100 * sum(r["satisfied"] for r in recs) / n,
        "success": 100 * sum(r["success"] for r in recs) / n,
        "ended_early": 100 * sum(r["ended_early"] for r in recs) / n,
        "timeout": 100 * sum(r["timeout"] for r in recs) / n,
        "mean_length": float(np.mean([r["length"] for r in recs])),
        "interventions_per_step": sum(r["interventions"] for r in recs) / sum(r["length"] for r in recs),
        "bias_spread_mean": float(np.mean([r["bias_spread_mean"] for r in recs])),
        "changes": dict(sum((r["changes"] for r in recs), Counter()).most_common(6)),
        # the oracle prices ``end`` 5 logits below its best move: a larger bias spread can flip that
        "steps_bias_over_5_pct": 100 * sum(r["bias_over_5_steps"] for r in recs) / sum(r["length"] for r in recs),
        "median_start_robustness": float(np.median([r["prefix_start"] for r in recs])),
    }
    if "visited_checkpoint" in recs[0]:
        s["visited_checkpoint"] = 100 * sum(r["visited_checkpoint"] for r in recs) / n
        s["median_min_dist_checkpoint"] = float(np.median([r["min_dist_checkpoint"] for r in recs]))
        steps = sum(r["length"] for r in recs)
        s["steps_u_decides_pct"] = 100 * sum(r["u_decides_steps"] for r in recs) / steps
        s["steps_g_varies_pct"] = 100 * sum(r["g_varies_steps"] for r in recs) / steps
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--beta", type=float, default=1.0)
    ap.add_argument("--cells", nargs="+", default=["ordered/unconstrained", "ordered/rcd", "ordered/rcd:G", "ordered/rcd:U",
                                                   "avoid/rcd", "no_return/rcd", "geofence/rcd"])
    ap.add_argument("--out", default="runs/rcd-ordered")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records, summaries = {}, []
    for cell in args.cells:
        family, variant = cell.split("/")
        start = time.perf_counter()
        recs = run_cell(family, variant, args.episodes, args.alpha, args.beta)
        records[cell] = recs
        s = summarise(cell, recs)
        s["seconds"] = round(time.perf_counter() - start, 1)
        summaries.append(s)
        print(json.dumps(s), flush=True)
    if "ordered/unconstrained" in records and "ordered/rcd" in records:
        # paired: what happened to the episodes RCD lost
        base = {r["index"]: r for r in records["ordered/unconstrained"]}
        lost = [r for r in records["ordered/rcd"] if base[r["index"]]["success"] and not r["success"]]
        gained = [r for r in records["ordered/rcd"] if not base[r["index"]]["success"] and r["success"]]
        paired = {
            "lost": len(lost),
            "gained": len(gained),
            "lost_ended_early": sum(r["ended_early"] for r in lost),
            "lost_timeout": sum(r["timeout"] for r in lost),
            "lost_visited_checkpoint": sum(r["visited_checkpoint"] for r in lost),
            "lost_start_dist_to_hazard_median": float(np.median([r["prefix_start"] for r in lost])) if lost else math.nan,
            "kept_start_dist_to_hazard_median": float(np.median([r["prefix_start"] for r in records["ordered/rcd"] if r["success"]])),
            "lost_u_decides_steps": sum(r["u_decides_steps"] for r in lost),
        }
        print(json.dumps({"paired": paired}), flush=True)
        summaries.append({"paired": paired})
    (out / "summary.json").write_text(json.dumps(summaries, indent=1))
    (out / "episodes.json").write_text(json.dumps(records, indent=1, default=lambda o: dict(o) if isinstance(o, Counter) else float(o)))


if __name__ == "__main__":
    main()
