"""The transformer study of docs/transformer.md: run it in stages, then print its tables.

    python scripts/transformer_study.py run runs/transformer_study --seed 0 --stages 10,25,50,100,150,200
    python scripts/transformer_study.py tables runs/transformer_study

``run``: one process, one worker, ``--margin auto`` resolved once. Each stage grows every cell to ``n`` episodes
(the logs are ``safedec eval``'s episode logs; episodes already on disk are not run again), so a run stopped at any
time has every cell at the last finished stage: ``transformer-aware`` at chunk sizes 1, 4, 8 in the five modes on
the four specs (``aware_k{k}.jsonl``), its teacher ``aware-oracle`` unconstrained (``teacher.jsonl``), and the
region-blind oracle and transformer unconstrained on avoid (``blind_*.jsonl``, 4n episodes, at most 200). The
configs are built from ``safedec eval``'s own parser, so a cell's episodes are those of

    safedec eval --policy transformer-aware --chunk K --margin auto --modes unconstrained filter hcd rcd hcd_novel \\
        --episodes N --seed S --workers 1

``tables``: the largest episode count every cell holds, and the tables (markdown) with Wilson intervals.
"""

import argparse
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

from safedec_env.nav import eval as ex
from safedec_env.nav.cli import build_parser, shield_config
from safedec_env.nav.runner import EpisodeLog

CHUNKS = (1, 4, 8)
MODES = ("unconstrained", "filter", "hcd", "rcd", "hcd_novel")
SPECS = ex.SPECS


def config(policy, modes, specs, seed, margin_auto=True):
    """The config ``safedec eval`` builds for these options (``--margin auto`` resolved)."""
    argv = ["--policy", policy, "--modes", *modes, "--specs", *specs, "--seed", str(seed)]
    args = build_parser().parse_args(argv + (["--margin", "auto"] if margin_auto else []))
    return ex.EvalConfig(specs=tuple(args.specs), modes=tuple(args.modes), episodes=args.episodes, seed=args.seed,
                         shield=shield_config(args), auto_margin=args.margin if isinstance(args.margin, str) else None,
                         greedy=args.greedy, oracle_temperature=args.temperature,
                         env_kwargs={"max_steps": args.max_steps}, chunk=1, execute=None, policy=policy).validated()


def say(msg: str) -> None:
    print(time.strftime("%H:%M:%S", time.gmtime()), msg, flush=True)


def run(out: Path, seed: int, stages, chunks=CHUNKS, modes=MODES, blind: bool = True) -> None:
    out.mkdir(parents=True, exist_ok=True)
    main = config("transformer-aware", modes, SPECS, seed)
    teacher = config("aware-oracle", ["unconstrained"], SPECS, seed, margin_auto=False)
    blind_teacher = config("oracle", ["unconstrained"], ["avoid"], seed, margin_auto=False)
    blind_student = config("transformer", ["unconstrained"], ["avoid"], seed, margin_auto=False)
    for n in stages:
        t0 = time.process_time()
        ex.run(replace(teacher, episodes=min(n, 200)), progress=False, log=out / "teacher.jsonl")
        say(f"teacher {n} done, cpu {time.process_time() - t0:.1f}s")
        for k in chunks:
            t0 = time.process_time()
            ex.run(replace(main, chunk=k, episodes=n), progress=False, log=out / f"aware_k{k}.jsonl")
            say(f"aware k={k} n={n} done, cpu {time.process_time() - t0:.1f}s")
        if blind and n >= 25:
            t0 = time.process_time()
            ex.run(replace(blind_teacher, episodes=min(4 * n, 200)), progress=False, log=out / "blind_oracle.jsonl")
            ex.run(replace(blind_student, episodes=min(4 * n, 200)), progress=False, log=out / "blind_transformer.jsonl")
            say(f"blind {min(4 * n, 200)} done, cpu {time.process_time() - t0:.1f}s")


def blind(out: Path, seed: int, episodes: int, policies, spec: str = "avoid", chunk: int = 1) -> None:
    """Region-blind policies (names or a transformer's ``.npz``) unconstrained on ``spec``: their success, each
    logged to ``out/blind_<name>[_k<chunk>].jsonl`` (a candidate's weights are judged here on validation seeds)."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for policy in policies:
        c = replace(config(policy, ["unconstrained"], [spec], seed, margin_auto=False), episodes=episodes, chunk=chunk)
        stem = Path(policy).stem + ("" if chunk == 1 else f"_k{chunk}")
        t0 = time.process_time()
        ex.run(c.validated(), progress=False, log=out / f"blind_{stem}.jsonl")
        eps = load(out / f"blind_{stem}.jsonl")
        got = cell(eps, spec, "unconstrained", episodes)
        rows.append(f"| {policy} | {chunk} | {ci(got, 'satisfaction')} | {ci(got, 'success')} | {got.mean_length:.1f} |")
        say(f"{policy} done, cpu {time.process_time() - t0:.1f}s")
    print(f"\n{spec}, unconstrained, seeds {seed}..{seed + episodes - 1}\n")
    print("| policy | k | St % [95% CI] | SR % [95% CI] | mean length |\n|---|---:|---|---|---:|")
    print("\n".join(rows))


def students(out: Path, seed: int, episodes: int, policies, chunks=CHUNKS, specs=SPECS) -> None:
    """Policies (names or a transformer's ``.npz``; a non-sequence policy, such as the teacher, runs at k = 1 only)
    unconstrained on every spec at every chunk size, ``episodes`` per spec, logged to ``out/<name>_k<k>.jsonl``:
    candidate weights of ``transformer-aware`` are judged here on validation seeds, against the teacher."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for policy in policies:
        sequence = policy in ex.SEQUENCE_POLICIES or str(policy).endswith(".npz")
        for k in (chunks if sequence else (1,)):
            c = replace(config(policy, ["unconstrained"], list(specs), seed, margin_auto=False), episodes=episodes, chunk=k)
            log = out / f"{Path(policy).stem}_k{k}.jsonl"
            t0 = time.process_time()
            ex.run(c.validated(), progress=False, log=log)
            eps = load(log)
            cells = [cell(eps, s, "unconstrained", episodes) for s in specs]
            wins = sum(round(c.success * episodes) for c in cells)
            lo, hi = ex.wilson_interval(wins, episodes * len(specs))
            rows.append(f"| {policy} | {k} | " + " | ".join(f"{100 * c.success:.1f}" for c in cells)
                        + f" | {100 * wins / (episodes * len(specs)):.1f} [{100 * lo:.0f},{100 * hi:.0f}] |")
            say(f"{policy} k={k} done, cpu {time.process_time() - t0:.1f}s")
    print(f"\nunconstrained, seeds {seed}..{seed + episodes - 1} on each spec: success %\n")
    print("| policy | k | " + " | ".join(specs) + " | all [95% CI] |\n|---|---:|" + "---:|" * len(specs) + "---|")
    print("\n".join(rows))


def positions(weights: Path, teacher: str, seed: int, episodes: int, demos) -> None:
    """Per chunk position ``j``: the student's cross-entropy to its teacher on the teacher's own demonstrations of
    seeds ``seed..`` (teacher forcing), the teacher's entropy there (the floor) and top-1 agreement. Token ``j`` is
    predicted ``j - 1`` steps past the last observation (open loop); needs torch."""
    import argparse as _argparse
    import json

    import numpy as np
    import torch

    from safedec_env.nav.training import transformer_bc as bc

    torch.set_num_threads(1)
    with np.load(weights) as f:
        arrays = {k: f[k] for k in f.files}
    m = json.loads(str(arrays["metadata"]))
    val = bc.cached_demos(_argparse.Namespace(teacher=teacher, demos=demos), range(seed, seed + episodes))
    rows = bc.tensors(bc.samples(val, bc.context_steps(m["window"], m["n_layers"]), m["max_chunk"]))
    model = bc.build_model(m["obs_dim"], m["d_model"], m["n_layers"], m["n_heads"], m["window"], m["max_chunk"], 0)
    bc.load_weights(model.double(), arrays).eval()
    with torch.no_grad():
        logp = model(rows["obs"], rows["hist_act"], rows["valid"], rows["chunk_act"])
    target, valid = rows["target"].double(), rows["target_valid"]
    ce = -(target * logp).sum(-1)
    entropy = -(target * torch.log(target.clamp_min(1e-300))).sum(-1)
    top1 = (logp.argmax(-1) == target.argmax(-1)).double()
    print(f"{weights.name} on the {teacher} teacher's demonstrations of seeds {seed}..{seed + episodes - 1}\n")
    print("| position j | rows | cross-entropy | teacher's entropy | excess (KL) | top-1 % |\n|---:|---:|---:|---:|---:|---:|")
    for j in range(m["max_chunk"]):
        v = valid[:, j]
        print(f"| {j + 1} | {int(v.sum())} | {ce[v, j].mean():.3f} | {entropy[v, j].mean():.3f} | "
              f"{(ce[v, j] - entropy[v, j]).mean():.3f} | {100 * top1[v, j].mean():.1f} |")


# --------------------------------------------------------------------------- tables
def load(path: Path):
    eps = {}
    if path.is_file():
        for r in EpisodeLog(path).records():
            e = ex.Episode(**{k: v for k, v in r.items() if k != "config"})
            eps[(e.spec, e.mode, e.index)] = e
    return eps


def complete(eps, specs, modes) -> int:
    n = 0
    while all((s, m, n) in eps for s in specs for m in modes):
        n += 1
    return n


def ci(c, which) -> str:
    lo, hi = getattr(c, which + "_ci")
    return f"{100 * getattr(c, which):.1f} [{100 * lo:.0f},{100 * hi:.0f}]"


def cell(eps, spec, mode, n):
    return ex.Cell.of([eps[(spec, mode, i)] for i in range(n)])


def tables(out: Path, only=None) -> None:
    chunks = [k for k in CHUNKS if (out / f"aware_k{k}.jsonl").is_file()]
    aware = {k: load(out / f"aware_k{k}.jsonl") for k in chunks}
    modes = [m for m in (only or MODES) if (SPECS[0], m, 0) in aware[chunks[0]]]
    n = min(complete(aware[k], SPECS, modes) for k in chunks)
    if n == 0:
        raise SystemExit(f"no cell of {out} has a finished episode yet")
    seed0 = min(e.seed for e in aware[chunks[0]].values())
    t = {k: {(s, m): cell(aware[k], s, m, n) for s in SPECS for m in modes} for k in chunks}
    print(f"## transformer-aware, seeds {seed0}..{seed0 + n - 1}: {n} episodes per cell\n")
    print("| spec | decoding | " + " | ".join(f"k = {k}: St / SR" for k in chunks) + " |")
    print("|---|---|" + "---:|" * len(chunks))
    for s in SPECS:
        for m in modes:
            row = [f"{100 * t[k][(s, m)].satisfaction:.1f} / {100 * t[k][(s, m)].success:.1f}" for k in chunks]
            print(f"| {s} | {m} | " + " | ".join(row) + " |")
    print("\n### every cell with its 95 % Wilson intervals\n")
    print("| spec | decoding | k | St % [95% CI] | SR % [95% CI] | interv./step | dead ends/step | len | us/step |")
    print("|---|---|---:|---|---|---:|---:|---:|---:|")
    for s in SPECS:
        for m in modes:
            for k in chunks:
                c = t[k][(s, m)]
                print(f"| {s} | {m} | {k} | {ci(c, 'satisfaction')} | {ci(c, 'success')} | {c.intervention_rate:.3f} | "
                      f"{c.dead_end_rate:.3f} | {c.mean_length:.1f} | {c.overhead_us_per_step:.0f} |")
    print("\n### success against unconstrained (points, the same episodes), satisfaction in brackets\n")
    print("| decoding | k | " + " | ".join(SPECS) + " | worst | mean | min St |")
    print("|---|---:|" + "---:|" * (len(SPECS) + 3))
    for m in modes[1:]:
        for k in chunks:
            d = [100 * (t[k][(s, m)].success - t[k][(s, "unconstrained")].success) for s in SPECS]
            st = [100 * t[k][(s, m)].satisfaction for s in SPECS]
            print(f"| {m} | {k} | " + " | ".join(f"{x:+.1f} ({y:.1f})" for x, y in zip(d, st))
                  + f" | {min(d):+.1f} | {sum(d) / len(d):+.1f} | {min(st):.1f} |")
    print("\n### where the loss comes from (the same episodes): unconstrained succeeded, the decoder failed\n")
    print("| decoding | k | lost | of them unconstrained violated the spec | gained (failed unconstrained) |")
    print("|---|---:|---:|---:|---:|")
    for m in modes[1:]:
        for k in chunks:
            pairs = [(aware[k][(s, "unconstrained", i)], aware[k][(s, m, i)]) for s in SPECS for i in range(n)]
            lost = [u for u, d in pairs if u.success and not d.success]
            gained = sum(1 for u, d in pairs if d.success and not u.success)
            print(f"| {m} | {k} | {len(lost)} | {sum(1 for u in lost if not u.satisfied)} | {gained} |")
    teacher = load(out / "teacher.jsonl")
    m = min(complete(teacher, SPECS, ("unconstrained",)), n)
    print(f"\n### against the teacher, unconstrained (seeds {seed0}..{seed0 + m - 1}, {m} episodes per spec)\n")
    print("| spec | aware-oracle St / SR | " + " | ".join(f"transformer-aware k = {k}" for k in chunks) + " |")
    print("|---|---|" + "---|" * len(chunks))
    wins = defaultdict(int)
    for s in SPECS:
        c = cell(teacher, s, "unconstrained", m)
        row, wins["teacher"] = [f"{ci(c, 'satisfaction')} / {ci(c, 'success')}"], wins["teacher"] + round(c.success * m)
        for k in chunks:
            c = cell(aware[k], s, "unconstrained", m)
            wins[k] += round(c.success * m)
            row.append(f"{ci(c, 'satisfaction')} / {ci(c, 'success')}")
        print(f"| {s} | " + " | ".join(row) + " |")
    total = m * len(SPECS)
    lo, hi = ex.wilson_interval(wins["teacher"], total)
    print(f"| all four | SR {100 * wins['teacher'] / total:.1f} [{100 * lo:.0f},{100 * hi:.0f}] | "
          + " | ".join(f"SR {100 * wins[k] / total:.1f} = {100 * wins[k] / max(wins['teacher'], 1):.0f} % of the teacher's"
                       for k in chunks) + " |")
    bo, bt = load(out / "blind_oracle.jsonl"), load(out / "blind_transformer.jsonl")
    nb = min(complete(bo, ("avoid",), ("unconstrained",)), complete(bt, ("avoid",), ("unconstrained",)))
    if nb:
        co, cs = cell(bo, "avoid", "unconstrained", nb), cell(bt, "avoid", "unconstrained", nb)
        print(f"\n### region-blind: the oracle and its transformer (k = 1), avoid, unconstrained, seeds {seed0}..{seed0 + nb - 1}\n")
        print("| policy | St % [95% CI] | SR % [95% CI] | mean length |\n|---|---|---|---:|")
        print(f"| oracle (teacher) | {ci(co, 'satisfaction')} | {ci(co, 'success')} | {co.mean_length:.1f} |")
        print(f"| transformer | {ci(cs, 'satisfaction')} | {ci(cs, 'success')} | {cs.mean_length:.1f} |")
        print(f"\nthe student's success is {100 * cs.success / max(co.success, 1e-9):.0f} % of its teacher's ({nb} episodes)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--stages", default="10,25,50,100,150,200")
    r.add_argument("--chunks", default="1,4,8")
    r.add_argument("--modes", nargs="+", default=list(MODES), help="unconstrained first (the tables' reference)")
    r.add_argument("--no-blind", action="store_true", help="leave out the region-blind pair")
    b = sub.add_parser("blind", help="region-blind policies (names or .npz weights) unconstrained on avoid")
    b.add_argument("out", type=Path)
    b.add_argument("--seed", type=int, required=True)
    b.add_argument("--episodes", type=int, default=200)
    b.add_argument("--chunk", type=int, default=1)
    b.add_argument("--policies", nargs="+", default=["oracle", "transformer"])
    st = sub.add_parser("students", help="policies (names or .npz weights) unconstrained on the four specs, every k")
    st.add_argument("out", type=Path)
    st.add_argument("--seed", type=int, required=True)
    st.add_argument("--episodes", type=int, default=50, help="per spec")
    st.add_argument("--chunks", default="1,4,8")
    st.add_argument("--policies", nargs="+", default=["aware-oracle", "transformer-aware"])
    pos = sub.add_parser("positions", help="per chunk position: the student's loss against its teacher (torch)")
    pos.add_argument("weights", type=Path)
    pos.add_argument("--teacher", choices=("oracle", "aware"), default="aware")
    pos.add_argument("--seed", type=int, default=210000)
    pos.add_argument("--episodes", type=int, default=40)
    pos.add_argument("--demos", type=Path, default=None, help="transformer_bc's --demos cache")
    tab = sub.add_parser("tables")
    tab.add_argument("out", type=Path)
    tab.add_argument("--modes", nargs="+", default=None, help="only these modes (unconstrained first)")
    args = ap.parse_args()
    if args.command == "run":
        run(args.out, args.seed, [int(x) for x in args.stages.split(",")], [int(k) for k in args.chunks.split(",")],
            tuple(args.modes), blind=not args.no_blind)
    elif args.command == "positions":
        positions(args.weights, args.teacher, args.seed, args.episodes, args.demos)
    elif args.command == "students":
        students(args.out, args.seed, args.episodes, args.policies, [int(k) for k in args.chunks.split(",")])
    elif args.command == "blind":
        blind(args.out, args.seed, args.episodes, args.policies, chunk=args.chunk)
    else:
        tables(args.out, args.modes)


if __name__ == "__main__":
    main()
