"""Behaviour cloning of SafeNav's planner oracle into the chunking transformer (:mod:`safedec_env.nav.transformer`).

Demonstrations: the oracle (region-blind ``OraclePolicy``, or ``AwareOraclePolicy`` with ``--teacher aware``) drives
SafeNav on layout seeds ``--seed`` .. (default 200000, disjoint from every evaluation seed: 0..199 and 1000..1199),
sampling its own actions at its temperature; every step records the observation, the executed action and the
teacher's log-probabilities. A training sample is a step ``t`` of an episode: the last ``window`` steps of history
(observations and executed actions), then the chunk's tokens; the targets are the teacher's distributions at steps
``t .. t+max_chunk-1`` of the same demonstration (teacher forcing: chunk token ``j`` enters as the action the
demonstration took). Loss: cross-entropy to the teacher's distribution, over the chunk positions inside the episode.

DAgger (``--dagger STUDENT.npz --dagger-seed S``): the student's own episodes on seeds ``S..``, each state it reaches
labelled by the teacher (:func:`relabel`), join the demonstrations. The shipped region-blind weights:

    python -m safedec_env.nav.training.transformer_bc --episodes 600 --val-episodes 40 --epochs 20 \\
        --d-model 32 --window 6 --keep-best --demos DEMOS --out blind_a.npz
    python -m safedec_env.nav.training.transformer_bc --episodes 600 --val-episodes 40 --epochs 12 \\
        --d-model 32 --window 6 --keep-best --demos DEMOS --dagger blind_a.npz --dagger-seed 230000 \\
        --dagger-episodes 300 --out python/safedec_env/nav/data/transformer_oracle.npz

The shipped region-aware weights (DAgger on the student's own chunks of 8):

    python -m safedec_env.nav.training.transformer_bc --teacher aware --episodes 1000 --val-episodes 40 --epochs 20 \\
        --d-model 32 --window 6 --keep-best --demos DEMOS --out aware_a.npz
    python -m safedec_env.nav.training.transformer_bc --teacher aware --episodes 1000 --val-episodes 40 --epochs 12 \\
        --d-model 32 --window 6 --keep-best --demos DEMOS --dagger aware_a.npz --dagger-seed 230000 \\
        --dagger-episodes 300 --dagger-chunk 8 --out python/safedec_env/nav/data/transformer_aware.npz

needs torch (the ``[sb3]`` extra); ``torch.set_num_threads(1)``. Writes the weights ``.npz`` (numpy inference, no
torch) with the curves and settings in its metadata; docs/transformer.md has the numbers.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from safedec_env.nav.transformer import FORMAT, alibi_slopes

N_ACTIONS = 5


# --------------------------------------------------------------------------- demonstrations
def _teachers(teacher: str, spec: str) -> Tuple[bool, Tuple[str, ...], Dict[str, Any], Any]:
    """Whether the teacher is the region-aware planner, its spec families, one unconstrained SafeNav wrapper per
    family, and the planner's class."""
    import gymnasium as gym

    import safedec_env  # noqa: F401  (registers SafeNav-v0)
    from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
    from safedec_env.nav.envs.oracle import OraclePolicy
    from safedec_env.nav.envs.regions import SPEC_FAMILIES
    from safedec_env.wrapper import SafeDecWrapper

    aware = teacher == "aware"
    families = tuple(SPEC_FAMILIES) if aware else (spec,)
    envs = {f: SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec=f), spec="env", mode="unconstrained")
            for f in families}
    return aware, families, envs, AwareOraclePolicy if aware else OraclePolicy


def _log_probs(logits: Any) -> np.ndarray:
    """The teacher's log-probabilities (A,) of its logits."""
    z = np.asarray(logits, dtype=np.float64)
    return z - (z.max() + np.log(np.exp(z - z.max()).sum()))


def collect(teacher: str, seeds: range, spec: str = "avoid", temperature: float = 0.7) -> List[Dict[str, np.ndarray]]:
    """One demonstration per layout seed: ``obs`` (T, obs_dim), ``actions`` (T,), ``teacher`` log-probs (T, A).

    ``teacher="oracle"``: the region-blind oracle on ``spec``, SafeNav's own observation. ``teacher="aware"``: the
    region-aware planner, seed ``i`` of the range under spec family ``SPEC_FAMILIES[i % 4]`` (``spec`` unused),
    the observation being the spec vector (:func:`~safedec_env.nav.training.spec_vector.spec_vector`: the
    regions' lidar, the progress, the per-action robustness and the family), read from an unconstrained
    shield: the student must see what its teacher plans around."""
    from safedec_env.nav.training.spec_vector import SpecVectorReader

    aware, families, envs, cls = _teachers(teacher, spec)
    demos = []
    for i, seed in enumerate(seeds):
        family = families[i % len(families)]
        env = envs[family]
        reader = SpecVectorReader(env) if aware else None
        policy = cls(env, temperature=temperature)
        policy.reset(seed)
        obs, _ = env.reset(seed=seed)
        rows_obs, rows_act, rows_logp, done = [], [], [], False
        while not done:
            logp = _log_probs(policy.logits(obs))
            a = int(policy.rng.choice(N_ACTIONS, p=np.exp(logp)))
            seen = reader.read(obs) if aware else obs
            rows_obs.append(np.asarray(seen, dtype=np.float64))
            rows_act.append(a)
            rows_logp.append(logp)
            obs, _, terminated, truncated, info = env.step(a)
            done = terminated or truncated
        demos.append({"obs": np.array(rows_obs), "actions": np.array(rows_act), "teacher": np.array(rows_logp),
                      "success": bool(info.get("success", False)), "satisfied": bool(info["safedec"]["satisfied"]),
                      "family": family})
    for env in envs.values():
        env.close()
    return demos


def relabel(teacher: str, student: Any, seeds: range, chunk: int = 1, spec: str = "avoid",
            temperature: float = 0.7) -> List[Dict[str, np.ndarray]]:
    """DAgger's data: the *student* (a transformer ``.npz``) drives SafeNav through the library's own loop
    (:func:`safedec_env.run_sequence_episode`, unconstrained, chunks of ``chunk`` tokens executed whole, tokens
    drawn from a generator seeded by the layout seed), and the teacher labels every state the student visits with
    its distribution there. Same layout as :func:`collect`: ``actions`` are the student's executed tokens, so a
    training row's chunk tokens are what the student did and its targets what the teacher would do at the states
    that led to (the exposure bias of cloning only the teacher's own states)."""
    from safedec_env.nav.training.spec_vector import SpecVectorReader
    from safedec_env.nav.transformer import load_transformer
    from safedec_env.sequence import run_sequence_episode

    aware, families, envs, cls = _teachers(teacher, spec)
    demos = []
    for i, seed in enumerate(seeds):
        family = families[i % len(families)]
        env = envs[family]
        reader = SpecVectorReader(env) if aware else None
        oracle, policy = cls(env, temperature=temperature), load_transformer(student, env)
        oracle.reset(seed)
        rows_obs: List[np.ndarray] = []
        rows_logp: List[np.ndarray] = []

        def label(record: Dict[str, Any]) -> None:  # the env is at the state the record's obs was observed in
            if record.get("terminated") or record.get("truncated"):
                return
            obs = record["obs"]
            rows_logp.append(_log_probs(oracle.logits(obs)))
            rows_obs.append(np.asarray(reader.read(obs) if aware else obs, dtype=np.float64))

        result = run_sequence_episode(env, policy, chunk, seed=seed, sample_seed=seed, on_step=label)
        info = result["info"]
        demos.append({"obs": np.array(rows_obs), "actions": np.array(result["executed"]), "teacher": np.array(rows_logp),
                      "success": bool(info.get("success", False)), "satisfied": bool(info["safedec"]["satisfied"]),
                      "family": family})
    for env in envs.values():
        env.close()
    return demos


def context_steps(window: int, n_layers: int) -> int:
    """Steps of history that reach ``o_t`` through ``n_layers`` sliding windows of ``2 * window - 2`` tokens: a
    training row holds them all, so its logits are exactly the cached inference's."""
    return n_layers * (window - 1) + 1


def samples(demos: List[Dict[str, np.ndarray]], steps_back: int, max_chunk: int) -> Dict[str, np.ndarray]:
    """Fixed-length training rows: ``2 * steps_back - 1`` history tokens (right-aligned, padded on the left) and
    ``max_chunk - 1`` chunk tokens."""
    S, c_len = steps_back, max_chunk - 1
    h_len = 2 * S - 1
    rows: Dict[str, List[Any]] = {k: [] for k in ("obs", "hist_act", "valid", "chunk_act", "target", "target_valid")}
    obs_dim = demos[0]["obs"].shape[1]
    for d in demos:
        T = len(d["actions"])
        for t in range(T):
            start = max(0, t - S + 1)
            steps = t - start + 1
            obs = np.zeros((S, obs_dim))
            obs[S - steps:] = d["obs"][start:t + 1]
            hist = np.zeros(S - 1, dtype=np.int64)  # the action executed after each observation but the last
            hist[S - steps:] = d["actions"][start:t]
            valid = np.zeros(h_len, dtype=bool)
            valid[h_len - (2 * steps - 1):] = True
            future = d["actions"][t:t + max_chunk]
            chunk = np.zeros(c_len, dtype=np.int64)
            chunk[:min(c_len, len(future))] = future[:c_len]
            target = np.zeros((max_chunk, N_ACTIONS))
            target[:len(future)] = np.exp(d["teacher"][t:t + max_chunk])
            tv = np.zeros(max_chunk, dtype=bool)
            tv[:len(future)] = True
            for k, v in zip(rows, (obs, hist, valid, chunk, target, tv)):
                rows[k].append(v)
    return {k: np.array(v) for k, v in rows.items()}


# --------------------------------------------------------------------------- the torch twin of the numpy model
def build_model(obs_dim: int, d_model: int, n_layers: int, n_heads: int, window: int, max_chunk: int, seed: int):
    import torch
    from torch import nn

    torch.manual_seed(seed)

    class Layer(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.ln1, self.ln2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
            self.qkv, self.out = nn.Linear(d_model, 3 * d_model), nn.Linear(d_model, d_model)
            self.fc1, self.fc2 = nn.Linear(d_model, 2 * d_model), nn.Linear(2 * d_model, d_model)

        def forward(self, x, bias):
            B, L, _ = x.shape
            dh = d_model // n_heads
            q, k, v = self.qkv(self.ln1(x)).split(d_model, dim=-1)
            q, k, v = (t.view(B, L, n_heads, dh).transpose(1, 2) for t in (q, k, v))
            att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dh) + bias, dim=-1)
            x = x + self.out((att @ v).transpose(1, 2).reshape(B, L, d_model))
            return x + self.fc2(nn.functional.gelu(self.fc1(self.ln2(x)), approximate="tanh"))

    class Model(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.obs = nn.Linear(obs_dim, d_model)
            self.action_emb = nn.Parameter(torch.randn(N_ACTIONS, d_model) * 0.1)
            self.type_emb = nn.Parameter(torch.randn(2, d_model) * 0.1)
            self.chunk_emb = nn.Parameter(torch.randn(max_chunk - 1, d_model) * 0.1)
            self.layers = nn.ModuleList(Layer() for _ in range(n_layers))
            self.lnf, self.head = nn.LayerNorm(d_model), nn.Linear(d_model, N_ACTIONS)
            self.register_buffer("obs_mean", torch.zeros(obs_dim, dtype=torch.float64))
            self.register_buffer("obs_std", torch.ones(obs_dim, dtype=torch.float64))
            self.register_buffer("slopes", torch.tensor(alibi_slopes(n_heads)))

        def forward(self, obs, hist_act, valid, chunk_act):
            """obs (B, S, obs_dim), hist_act (B, S-1), valid (B, 2S-1), chunk_act (B, C): the log-probs read at
            o_t and at the chunk's tokens, (B, C+1, A)."""
            B, S = obs.shape[0], obs.shape[1]
            o = self.obs(((obs - self.obs_mean) / self.obs_std).to(self.obs.weight.dtype)) + self.type_emb[0]
            a = self.action_emb[hist_act] + self.type_emb[1]
            hist = torch.stack([o[:, :-1], a], dim=2).reshape(B, 2 * (S - 1), d_model)
            c = self.action_emb[chunk_act] + self.chunk_emb[: chunk_act.shape[1]]
            x = torch.cat([hist, o[:, -1:], c], dim=1)
            L, last = x.shape[1], 2 * S - 2  # last: the position of o_t
            pos = torch.arange(L)
            distance = pos[:, None] - pos[None, :]
            in_chunk = pos > last
            # history queries: the 2W-2 tokens before; chunk queries: the window ending at o_t and the chunk so far
            reach = torch.where(in_chunk[:, None], (last - pos[None, :]) <= 2 * window - 2, distance <= 2 * window - 2)
            reach = reach | (in_chunk[:, None] & in_chunk[None, :])
            keys = torch.cat([valid, torch.ones(B, chunk_act.shape[1], dtype=torch.bool)], dim=1)
            allowed = ((distance >= 0) & reach)[None] & keys[:, None, :]
            allowed = allowed | torch.eye(L, dtype=torch.bool)[None]  # a padding query sees itself (no NaN)
            bias = -self.slopes.to(x.dtype)[None, :, None, None] * distance.to(x.dtype)[None, None]
            bias = bias.masked_fill(~allowed[:, None], float("-inf"))
            for layer in self.layers:
                x = layer(x, bias)
            return torch.log_softmax(self.head(self.lnf(x[:, last:])), dim=-1)

    return Model()


def export(model, meta: Dict[str, Any]) -> Dict[str, np.ndarray]:
    """The numpy layout :class:`~safedec_env.nav.transformer.TransformerPolicy` reads."""
    arrays = {"obs_w": model.obs.weight, "obs_b": model.obs.bias, "action_emb": model.action_emb,
              "type_emb": model.type_emb, "chunk_emb": model.chunk_emb, "lnf_w": model.lnf.weight,
              "lnf_b": model.lnf.bias, "head_w": model.head.weight, "head_b": model.head.bias,
              "obs_mean": model.obs_mean, "obs_std": model.obs_std}
    for i, layer in enumerate(model.layers):
        for name in ("ln1", "ln2", "qkv", "out", "fc1", "fc2"):
            m = getattr(layer, name)
            arrays[f"l{i}.{name}_w"], arrays[f"l{i}.{name}_b"] = m.weight, m.bias
    out = {k: v.detach().double().numpy().copy() for k, v in arrays.items()}
    out["metadata"] = np.array(json.dumps({"format": FORMAT, **meta}))
    return out


def load_weights(model, arrays: Dict[str, np.ndarray]):
    """The inverse of :func:`export`: the ``.npz`` arrays into a torch model of the same shape (in its dtype)."""
    import torch

    named = dict(model.named_parameters())
    named.update(dict(model.named_buffers()))
    key = {"obs_w": "obs.weight", "obs_b": "obs.bias", "lnf_w": "lnf.weight", "lnf_b": "lnf.bias",
           "head_w": "head.weight", "head_b": "head.bias"}
    with torch.no_grad():
        for name, value in arrays.items():
            if name == "metadata":
                continue
            if name.startswith("l") and "." in name:
                layer, rest = name.split(".")
                part, kind = rest.rsplit("_", 1)
                target = f"layers.{layer[1:]}.{part}.{'weight' if kind == 'w' else 'bias'}"
            else:
                target = key.get(name, name)
            named[target].copy_(torch.from_numpy(np.asarray(value)).to(named[target].dtype))
    return model


def tensors(rows: Dict[str, np.ndarray]):
    import torch

    return {k: torch.from_numpy(v) for k, v in rows.items()}


def loss_of(model, batch) -> Tuple[Any, Any]:
    logp = model(batch["obs"], batch["hist_act"], batch["valid"], batch["chunk_act"])
    ce = -(batch["target"].to(logp.dtype) * logp).sum(-1)
    w = batch["target_valid"].to(logp.dtype)
    return (ce * w).sum() / w.sum(), ((logp.argmax(-1) == batch["target"].argmax(-1)).to(logp.dtype) * w).sum() / w.sum()


def cached_demos(args: argparse.Namespace, seeds: range, student: Any = None) -> List[Dict[str, np.ndarray]]:
    """:func:`collect` (or, with ``student``, :func:`relabel` at ``--dagger-chunk``), kept in ``--demos DIR`` (one
    file per teacher, student and seed range) so a second run reuses them."""
    make = (lambda: collect(args.teacher, seeds)) if student is None else \
        (lambda: relabel(args.teacher, student, seeds, args.dagger_chunk))
    if args.demos is None:
        return make()
    name = f"{args.teacher}_{seeds.start}_{seeds.stop}.npz"
    if student is not None:
        import hashlib

        digest = hashlib.sha256(Path(student).read_bytes()).hexdigest()[:10]
        name = f"dagger_{digest}_k{args.dagger_chunk}_" + name
    path = Path(args.demos) / name
    if path.is_file():
        with np.load(path) as f:
            n = int(f["n"])
            return [{"obs": f[f"obs{i}"], "actions": f[f"actions{i}"], "teacher": f[f"teacher{i}"],
                     "success": bool(f["success"][i]),  # a cache of an earlier version lacks the last two
                     "satisfied": bool(f["satisfied"][i]) if "satisfied" in f.files else False,
                     "family": str(f["family"][i]) if "family" in f.files else "avoid"} for i in range(n)]
    demos = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{k}{i}": d[k] for i, d in enumerate(demos) for k in ("obs", "actions", "teacher")}
    np.savez_compressed(path, n=len(demos), success=np.array([d["success"] for d in demos]),
                        satisfied=np.array([d["satisfied"] for d in demos]),
                        family=np.array([d["family"] for d in demos]), **arrays)
    return demos


def train(args: argparse.Namespace) -> Dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    started = time.time()
    train_seeds = range(args.seed, args.seed + args.episodes)
    val_seeds = range(args.seed + 10000, args.seed + 10000 + args.val_episodes)
    demos, val_demos = cached_demos(args, train_seeds), cached_demos(args, val_seeds)
    teacher_demos = len(demos)
    dagger_seeds = [range(s, s + args.dagger_episodes) for s in args.dagger_seed]
    for student, seeds in zip(args.dagger, dagger_seeds):  # DAgger: the students' own states, labelled by the teacher
        demos = demos + cached_demos(args, seeds, student)
    collected = time.time() - started
    S = context_steps(args.window, args.layers)
    rows, val_rows = samples(demos, S, args.max_chunk), samples(val_demos, S, args.max_chunk)
    obs_dim = rows["obs"].shape[-1]
    model = build_model(obs_dim, args.d_model, args.layers, args.heads, args.window, args.max_chunk, args.torch_seed)
    flat = np.concatenate([d["obs"] for d in demos])
    model.obs_mean.copy_(torch.from_numpy(flat.mean(0)))
    model.obs_std.copy_(torch.from_numpy(flat.std(0) + 1e-3))
    data, val = tensors(rows), tensors(val_rows)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    n = len(rows["obs"])
    steps = args.epochs * math.ceil(n / args.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps, pct_start=0.1)
    gen = torch.Generator().manual_seed(args.torch_seed)
    curve, best = [], (math.inf, 0, None)
    for epoch in range(args.epochs):
        model.train()
        order, total = torch.randperm(n, generator=gen), 0.0
        for i in range(0, n, args.batch):
            idx = order[i:i + args.batch]
            loss, _ = loss_of(model, {k: v[idx] for k, v in data.items()})
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        model.eval()
        with torch.no_grad():
            vl, va = loss_of(model, val)
        curve.append({"epoch": epoch + 1, "train_loss": total / n, "val_loss": float(vl), "val_top1": float(va),
                      "seconds": round(time.time() - started, 1)})
        print(json.dumps(curve[-1]), flush=True)
        if args.keep_best and float(vl) < best[0]:  # the validation seeds choose the epoch, never an evaluation seed
            best = (float(vl), epoch + 1, {k: v.detach().clone() for k, v in model.state_dict().items()})
    if args.keep_best:
        model.load_state_dict(best[2])
    meta = {"d_model": args.d_model, "n_layers": args.layers, "n_heads": args.heads, "window": args.window,
            "max_chunk": args.max_chunk, "obs_dim": obs_dim, "n_actions": N_ACTIONS, "teacher": args.teacher,
            "train_seeds": [train_seeds.start, train_seeds.stop], "val_seeds": [val_seeds.start, val_seeds.stop],
            "observation": "spec_vector" if args.teacher == "aware" else "safenav",
            "families": sorted({d["family"] for d in demos}),
            "teacher_demos": teacher_demos, "dagger": [{"student": str(p), "seeds": [r.start, r.stop],
                                                        "chunk": args.dagger_chunk}
                                                       for p, r in zip(args.dagger, dagger_seeds)],
            "teacher_success_train": float(np.mean([d["success"] for d in demos[:teacher_demos]])),
            "teacher_satisfied_train": float(np.mean([d["satisfied"] for d in demos[:teacher_demos]])), "samples": n,
            "epochs": args.epochs, "kept_epoch": best[1] if args.keep_best else args.epochs, "lr": args.lr, "batch": args.batch, "torch_seed": args.torch_seed,
            "collect_seconds": round(collected, 1), "wall_seconds": round(time.time() - started, 1), "curve": curve}
    np.savez_compressed(args.out, **export(model, meta))
    return meta


def main(argv: Any = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--teacher", choices=("oracle", "aware"), default="oracle")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--val-episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=200000, help="first layout seed of the demonstrations")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--d-model", type=int, default=64)
    ap.add_argument("--layers", type=int, default=2)
    ap.add_argument("--heads", type=int, default=4)
    ap.add_argument("--window", type=int, default=8, help="steps of history the model attends to")
    ap.add_argument("--max-chunk", type=int, default=8)
    ap.add_argument("--keep-best", action="store_true", help="ship the epoch of lowest validation loss (else the last)")
    ap.add_argument("--torch-seed", type=int, default=0)
    ap.add_argument("--demos", type=Path, default=None, help="keep / reuse the demonstrations in this directory")
    ap.add_argument("--dagger", type=Path, nargs="*", default=[],
                    help="DAgger: students (.npz) whose own episodes, labelled by the teacher, join the demonstrations")
    ap.add_argument("--dagger-seed", type=int, nargs="*", default=[],
                    help="first layout seed of each student's episodes (one per --dagger)")
    ap.add_argument("--dagger-episodes", type=int, default=200)
    ap.add_argument("--dagger-chunk", type=int, default=1, help="the students' chunk (executed whole)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if len(args.dagger) != len(args.dagger_seed):
        ap.error(f"give one --dagger-seed per --dagger student ({len(args.dagger)} students, {len(args.dagger_seed)} seeds)")
    meta = train(args)
    print(json.dumps({k: v for k, v in meta.items() if k != "curve"}))


if __name__ == "__main__":
    main()
