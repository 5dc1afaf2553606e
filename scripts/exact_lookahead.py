"""The ceiling of a model that predicts contact: ``ppo-spec`` on no_return under ``hcd_novel`` with each action's next
state simulated on the env itself (``dynamics="simulate"``: exact lookahead, so a contact is neither a fault nor a
surprise), margin 0, episode ``i`` of ``--seed S`` on the stream ``[S, i]`` as ``safedec eval`` runs it
(docs/training.md, "Session 15").

    python scripts/exact_lookahead.py --seed 250000 --first 0 --last 599

The restore check runs as ``dynamics="simulate"`` has it (each episode's first steps; SafeNav declares its
per-step buffers in ``safedec_scratch``), and the spec-vector policy reads the pose given to the wrapper.
"""

from __future__ import annotations

import argparse
import json

from safedec_env.nav.envs.safenav import UNICYCLE
from safedec_env.nav.eval import EvalConfig, make_env, run_episode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=250000)
    p.add_argument("--first", type=int, default=0)
    p.add_argument("--last", type=int, default=199)
    p.add_argument("--policy", default="ppo-spec")
    args = p.parse_args()
    cfg = EvalConfig(specs=("no_return",), modes=("hcd_novel",), policy=args.policy, seed=args.seed,
                     episodes=args.last + 1).validated()
    # the pose SafeNav's own model declares (x, y, heading), which a simulation cannot know
    pair = make_env(cfg, "no_return", "hcd_novel", dynamics="simulate", pose=UNICYCLE.pose)
    for i in range(args.first, args.last + 1):
        ep = run_episode(cfg, "no_return", "hcd_novel", i, env=pair)
        print(json.dumps({"seed": ep.seed, "success": ep.success, "satisfied": ep.satisfied, "length": ep.length,
                          "dead_ends": ep.dead_ends, "robustness": round(ep.robustness, 4)}), flush=True)


if __name__ == "__main__":
    main()
