"""Where ``safedec eval``'s episodes run, and the log that makes a run resumable.

Every episode of a cell is one task ``(config, spec, mode, index)``: its outcome
depends on nothing else (episode ``i`` resets with seed ``seed + i`` and draws
from the stream ``[seed, i]``), so tasks may run in any order, on any worker,
and a lost one may simply run again. Envs are built once per worker process
and reused (:func:`cached_env` keeps a small cache), so a task costs an
episode, not an env construction. The experiment (:mod:`safedec_env.nav.eval`)
defines the task and its record; this module knows neither.

Backends run tasks and yield them as they finish:

- :class:`LocalBackend`: in this process (``workers=1``) or in spawned worker
  processes, episode ``i`` of every cell on worker ``i % workers`` (the
  default; needs nothing installed or running);
- :class:`RayBackend`: Ray tasks on a running cluster (``address`` or
  ``RAY_ADDRESS``) or on a local Ray started for the run, wherever Ray puts
  them (not pinned: a seed's cells may meet on different workers, and each
  then computes what the local workers' caches would replay). A task whose
  worker dies is retried by Ray (``max_retries``); an exception inside an
  episode is not retried (it is a bug, and would fail again).

:class:`EpisodeLog` appends each finished episode to ``episodes.jsonl`` as one
JSON line carrying its configuration's hash (:func:`safedec_env.nav.eval.config_hash`), so a run
killed at any point keeps every finished episode; :func:`open_run` checks on
``--resume`` that the run on disk was made with the same settings.
"""

from __future__ import annotations

import json
import os
import signal
from collections import OrderedDict
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

Key = Tuple[str, str, int]
Task = Tuple[Any, str, str, int]

LOG_NAME = "episodes.jsonl"
MANIFEST_NAME = "run.json"


class MissingExtra(ImportError):
    """An optional dependency (an extra of the package) is not installed."""


# --- one task ----------------------------------------------------------------------

#: Envs by key (the experiment's (config, spec, mode)) with their closers, least recently used first; per worker process.
_ENVS: "OrderedDict[Any, Tuple[Any, Callable[[Any], None]]]" = OrderedDict()
#: A run uses one env per spec and mode (16); an ablation adds a config or two.
_MAX_ENVS = 24


def cached_env(key: Any, make: Callable[[], Any], close: Callable[[Any], None]) -> Any:
    """This worker's env for ``key`` (``make()`` on first use); the least recently used beyond
    ``_MAX_ENVS`` are closed with ``close(env)``."""
    entry = _ENVS.pop(key, None)
    if entry is None:
        entry = (make(), close)
    _ENVS[key] = entry
    while len(_ENVS) > _MAX_ENVS:
        _, (old, closer) = _ENVS.popitem(last=False)
        closer(old)
    return entry[0]


def close_envs() -> None:
    """Closes this process's cached envs."""
    while _ENVS:
        _, (env, closer) = _ENVS.popitem()
        closer(env)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the driver stops the run and
    # keeps what is logged; a worker just finishes its episode.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# --- backends ------------------------------------------------------------------------


def episode_index(task: Tuple[Any, ...]) -> int:
    """A task's episode index (:data:`Task`'s last field): the key that pins it to a worker."""
    return int(task[3])


class LocalBackend:
    """Tasks in this process (``workers=1``) or in ``workers`` spawned processes
    (spawn: MuJoCo and its GL contexts are not fork-safe), each task pinned to
    one of them by ``pin(task) % workers`` (default: its episode index).

    Why pinned: episode ``i`` of every cell resets with the same seed, so its
    cells meet the same home, placement and, until their shields first act
    differently, the same primitive transitions; a worker that runs all of them
    computes these once and replays them from its caches
    (:mod:`safedec_env.nav.envs.scene_cache`), where a shared pool would split a
    seed's cells between workers that each compute them. The results do not
    depend on it (a task's outcome depends on nothing else), only the time.

    Each worker is a one-process executor that lives until :meth:`close`, so
    its envs serve every run given this backend. If a worker process dies,
    it is restarted and its unfinished tasks run again, up to
    ``max_restarts`` restarts per call."""

    name = "local"
    #: tasks submitted to a worker at a time
    IN_FLIGHT = 2

    def __init__(self, workers: int = 1, max_restarts: int = 3, pin: Callable[[Tuple[Any, ...]], int] = episode_index) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers
        self.max_restarts = max_restarts
        self.pin = pin
        self._pools: List[Any] = [None] * workers

    def worker_of(self, task: Tuple[Any, ...]) -> int:
        """The worker (0 .. workers - 1) that runs ``task``."""
        return self.pin(task) % self.workers

    def imap_unordered(self, fn: Callable[..., Any], tasks: Sequence[Tuple[Any, ...]]) -> Iterator[Tuple[Tuple[Any, ...], Any]]:
        """Yields ``(task, fn(*task))`` for every task, as each finishes. Each worker runs its
        tasks in their order, with ``IN_FLIGHT`` of them submitted at a time (one running, the
        next queued), so the driver's bookkeeping stays small for long runs."""
        if self.workers == 1:
            for task in tasks:
                yield task, fn(*task)
            return
        from collections import deque
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        queues: List[Any] = [deque() for _ in range(self.workers)]
        for task in tasks:
            queues[self.worker_of(task)].append(task)
        in_flight = [0] * self.workers
        pending: Dict[Any, Tuple[int, Tuple[Any, ...]]] = {}
        broken: set = set()
        restarts = 0

        def fill(w: int) -> None:
            while queues[w] and in_flight[w] < self.IN_FLIGHT:
                task = queues[w].popleft()
                pending[self._executor(w).submit(fn, *task)] = (w, task)
                in_flight[w] += 1

        try:
            for w in range(self.workers):
                fill(w)
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    w, task = pending.pop(future)
                    in_flight[w] -= 1
                    if isinstance(future.exception(), BrokenProcessPool):
                        queues[w].appendleft(task)  # its worker died: it runs again
                        broken.add(w)
                    else:
                        yield task, future.result()
                for w in range(self.workers):
                    if w in broken:
                        if in_flight[w]:
                            continue  # the dead worker's other tasks have not failed yet
                        broken.discard(w)
                        self._pools[w].shutdown(wait=True, cancel_futures=True)
                        self._pools[w] = None
                        restarts += 1
                        if restarts > self.max_restarts:
                            left = sum(len(q) for q in queues) + len(pending)
                            raise RuntimeError(
                                f"worker processes died {restarts} times; {left} tasks did not finish "
                                "(every finished episode is in the run's log: rerun with --resume)"
                            )
                    fill(w)
        finally:
            for future in pending:
                future.cancel()

    def _executor(self, w: int) -> Any:
        if self._pools[w] is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pools[w] = ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=_ignore_sigint
            )
        return self._pools[w]

    def close(self) -> None:
        close_envs()
        for w, pool in enumerate(self._pools):
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
                self._pools[w] = None

    def __enter__(self) -> "LocalBackend":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def describe(self) -> str:
        return f"{self.workers} local worker(s)" if self.workers > 1 else "1 worker (this process)"


def _apply(fn: Callable[..., Any], *args: Any) -> Any:
    return fn(*args)


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingExtra(
            "--backend ray needs Ray, which is not installed: pip install 'safedec-env[ray]' (or pip install 'ray>=2.10')"
        ) from None
    return ray


class RayBackend:
    """Ray tasks, one per episode. Joins the cluster at ``address`` (or
    ``RAY_ADDRESS``); with neither, starts a local Ray of ``workers`` CPUs for
    as long as this backend is open. If Ray is already initialised in this
    process, uses it as it is."""

    name = "ray"

    def __init__(self, workers: Optional[int] = None, address: Optional[str] = None, max_retries: int = 3) -> None:
        ray = import_ray()
        self.max_retries = max_retries
        self._started = False
        self._apply: Any = None
        address = address or os.environ.get("RAY_ADDRESS") or None
        if not ray.is_initialized():
            if address is None:
                # The workers import this very package (as spawned pool workers
                # do), not whichever one their PYTHONPATH would find first.
                here = str(Path(__file__).resolve().parents[2])
                saved = os.environ.get("PYTHONPATH")
                os.environ["PYTHONPATH"] = here + (os.pathsep + saved if saved else "")
                try:
                    # "local": a new Ray of exactly `workers` CPUs, never a cluster
                    # that happens to run on this machine (that one needs --address).
                    ray.init(
                        address="local",
                        num_cpus=workers or os.cpu_count() or 1,
                        include_dashboard=False,
                        # The tasks pass configs and episodes of a few hundred bytes.
                        object_store_memory=100 * 1024 * 1024,
                        logging_level="warning",
                    )
                finally:
                    if saved is None:
                        del os.environ["PYTHONPATH"]
                    else:
                        os.environ["PYTHONPATH"] = saved
            else:
                ray.init(address=address, logging_level="warning")
            self._started = True
        self.address = address or "local"
        self.cpus = int(ray.cluster_resources().get("CPU", 1))

    def imap_unordered(self, fn: Callable[..., Any], tasks: Sequence[Tuple[Any, ...]]) -> Iterator[Tuple[Tuple[Any, ...], Any]]:
        """Yields ``(task, fn(*task))`` for every task, as each finishes. At
        most a few tasks per cluster CPU are in flight, so the driver's
        bookkeeping stays small for long sweeps and workers never wait."""
        ray = import_ray()
        if self._apply is None:
            # Worker death (a crash, a lost node) is retried; exceptions raised
            # by the episode are not (they would fail again).
            self._apply = ray.remote(num_cpus=1, max_retries=self.max_retries)(_apply)
        todo = list(tasks)[::-1]
        in_flight = max(4, 4 * self.cpus)
        pending: Dict[Any, Tuple[Any, ...]] = {}
        try:
            while todo or pending:
                while todo and len(pending) < in_flight:
                    task = todo.pop()
                    pending[self._apply.remote(fn, *task)] = task
                refs = list(pending)
                done, rest = ray.wait(refs, num_returns=1)
                if rest:  # and whatever else is ready: one sweep, not one wait per episode
                    done += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
                for ref in done:
                    task = pending.pop(ref)
                    yield task, ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=False)

    def close(self) -> None:
        if self._started:
            import_ray().shutdown()
            self._started = False

    def __enter__(self) -> "RayBackend":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def describe(self) -> str:
        return f"Ray at {self.address}, {self.cpus} CPU(s)"


def make_backend(backend: str = "local", workers: int = 1, address: Optional[str] = None) -> Any:
    """``"local"`` (a process pool, or this process for ``workers=1``) or
    ``"ray"`` (``address``, ``RAY_ADDRESS``, else a local Ray of ``workers`` CPUs)."""
    if backend == "local":
        if address:
            raise ValueError("--address is for --backend ray")
        return LocalBackend(workers)
    if backend == "ray":
        return RayBackend(workers=workers, address=address)
    raise ValueError(f"unknown backend {backend!r}; choose local or ray")


# --- the episode log -----------------------------------------------------------------


class EpisodeLog:
    """Finished episodes, one JSON line each: ``{"config": <hash>, <Episode
    fields but the trajectory>}``. Appended and flushed as each episode
    finishes, so a killed run loses at most the line being written; that
    torn last line is dropped when the log is next opened."""

    def __init__(self, path: Path, record: Callable[..., Any] = dict) -> None:
        self.path = Path(path)
        #: what :meth:`episodes` builds from a line (a dataclass takes the fields it declares)
        self.record = record
        self._file: Any = None

    def records(self) -> List[dict]:
        if not self.path.is_file():
            return []
        lines = self.path.read_text().split("\n")
        # A complete record ends with "\n": the last piece is "" or a torn line.
        out = []
        for number, line in enumerate(lines[:-1], start=1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise ValueError(
                    f"{self.path}, line {number}, is not an episode record ({err}); "
                    "delete the file (or the line) to start over, or choose another --out"
                ) from None
        return out

    def episodes(self, config_hash: str) -> Dict[Key, Any]:
        """The logged episodes of a configuration, by (spec, mode, index);
        the first record of a key wins (a repeat is the same episode)."""
        names = {f.name for f in fields(self.record)} if is_dataclass(self.record) else None
        found: Dict[Key, Any] = {}
        for record in self.records():
            if record.get("config") != config_hash:
                continue
            key = (record["spec"], record["mode"], record["index"])
            found.setdefault(key, self.record(**{k: v for k, v in record.items() if names is None or k in names}))
        return found

    def append(self, config_hash: str, episode: Any) -> None:
        if self._file is None:
            self._open()
        record = {"config": config_hash}
        record.update((k, v) for k, v in asdict(episode).items() if k != "trajectory")
        # JSON floats are Python's shortest repr: values round-trip exactly.
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_file():
            data = self.path.read_bytes()
            keep = data.rfind(b"\n") + 1
            if keep != len(data):  # a torn last line from a killed run
                with self.path.open("r+b") as f:
                    f.truncate(keep)
        self._file = self.path.open("a")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __len__(self) -> int:
        return len(self.records())


def open_run(out_dir: Path, settings: Dict[str, Any], resume: bool, record: Callable[..., Any] = dict) -> Tuple[EpisodeLog, int]:
    """The episode log of the run in ``out_dir`` and how many episodes it
    already holds. ``settings`` (JSON-able; what decides the results) is
    written to ``run.json``. With ``resume``, the run on disk must have the
    same settings except ``episodes``; without it, a previous log is kept
    aside as ``episodes.previous.jsonl`` and the run starts over."""
    out_dir = Path(out_dir)
    manifest = out_dir / MANIFEST_NAME
    log = EpisodeLog(out_dir / LOG_NAME, record)
    settings = json.loads(json.dumps(settings))  # tuples -> lists, as read back
    if resume and manifest.is_file():
        old = json.loads(manifest.read_text())
        differ = [
            f"{name}: {old.get(name)!r} on disk, {settings.get(name)!r} now"
            for name in sorted(set(old) | set(settings))
            if name != "episodes" and old.get(name) != settings.get(name)
        ]
        if differ:
            raise ValueError(
                f"--resume: the run in {out_dir} was made with other settings ({'; '.join(differ)}). "
                f"Resume it with its settings, or start a new run with another --out (or without --resume)."
            )
        held = len(log)
    else:
        if log.path.is_file() and not resume:
            log.path.replace(out_dir / "episodes.previous.jsonl")
        held = len(log)
        out_dir.mkdir(parents=True, exist_ok=True)
    manifest.write_text(json.dumps(settings, indent=1) + "\n")
    return log, held


def run_tasks(
    backend: Any,
    tasks: Iterable[Task],
    on_episode: Callable[[Key, Any], None],
    fn: Callable[..., Any],
) -> None:
    """Runs ``fn(*task)`` for every task on ``backend``; ``on_episode(key,
    episode)`` once per key, however often the backend ran its task."""
    seen = set()
    for task, episode in backend.imap_unordered(fn, list(tasks)):
        key = (task[1], task[2], task[3])
        if key in seen:
            continue
        seen.add(key)
        on_episode(key, episode)


# --- comparing two runs ----------------------------------------------------------------

#: Fields of an episode record that measure the machine, not the episode (left out of a comparison).
TIMING_FIELDS = ("overhead_seconds",)


def _records_by_episode(path: Path) -> Dict[Tuple[str, str, str, int], dict]:
    """A log's records by (policy, spec, mode, index), the first of a key winning (as :meth:`EpisodeLog.episodes`)."""
    found: Dict[Tuple[str, str, str, int], dict] = {}
    for record in EpisodeLog(path).records():
        found.setdefault((record["policy"], record["spec"], record["mode"], record["index"]), record)
    return found


def compare_logs(before: Path, after: Path, ignore: Sequence[str] = TIMING_FIELDS, show: int = 5) -> Dict[str, Any]:
    """Episode by episode, the records two runs share (``episodes.jsonl`` files, or the run directories
    holding them), on every field but ``ignore`` and the configuration hash (which code version made a
    record is not its outcome). Returns ``identical``, ``differing`` (the count of each), ``only_before``
    and ``only_after`` (episodes one run lacks), ``other_hash`` (shared episodes logged under another
    configuration hash: the settings or the package version differ) and ``first`` (up to ``show``
    differences: the episode's key and ``{field: (before, after)}``)."""
    logs = [Path(p) / LOG_NAME if Path(p).is_dir() else Path(p) for p in (before, after)]
    for path in logs:
        if not path.is_file():
            raise FileNotFoundError(f"no episode log at {path} (give a run's --out directory or its {LOG_NAME})")
    old, new = (_records_by_episode(path) for path in logs)
    left_out = set(ignore) | {"config"}
    identical, first = 0, []
    shared = [key for key in old if key in new]
    for key in shared:
        a, b = old[key], new[key]
        changed = {name: (a.get(name), b.get(name)) for name in sorted((set(a) | set(b)) - left_out)
                   if a.get(name) != b.get(name)}
        if changed:
            if len(first) < show:
                first.append((key, changed))
        else:
            identical += 1
    return {
        "identical": identical,
        "differing": len(shared) - identical,
        "only_before": sum(key not in new for key in old),
        "only_after": sum(key not in old for key in new),
        "other_hash": sum(old[key].get("config") != new[key].get("config") for key in shared),
        "first": first,
    }


def describe_comparison(result: Dict[str, Any]) -> str:
    """:func:`compare_logs`'s result as the lines ``scripts/compare_runs.py`` prints."""
    lines = [f"{result['identical']} identical, {result['differing']} differing "
             f"(of {result['identical'] + result['differing']} episodes in both runs; "
             f"{result['only_before']} only in the first, {result['only_after']} only in the second)"]
    if result["other_hash"]:
        lines.append(f"{result['other_hash']} of the shared episodes were logged under another configuration hash")
    for (policy, spec, mode, index), changed in result["first"]:
        fields_text = ", ".join(f"{name}: {a!r} -> {b!r}" for name, (a, b) in changed.items())
        lines.append(f"  {policy} {spec} {mode} episode {index}: {fields_text}")
    return "\n".join(lines)
