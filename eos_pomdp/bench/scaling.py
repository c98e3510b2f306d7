"""How the embodied benchmark's wall time shrinks with Ray workers (``eos-pomdp bench scaling``).

One run of :func:`~eos_pomdp.bench.embodied.run_bench_embodied` per worker count on the same scenes, each timed
from the call to its summary, Ray's start-up and shut-down included. A warm-up run first (with the most workers)
fills the persistent compilation cache for every shape bucket of the scenes, so that no timed run compiles what
another found in the cache. Every run's per-scene rows are compared with those of the run of the fewest workers
(:func:`~eos_pomdp.bench.compare.compare`: timings and compilation counts left out): the speed-up is only worth
reporting when the rows are the same. Beside it, two ceilings the machine sets: :func:`cpu_capacity`, the speed-up of
N processes running the same CPU-bound loop at once (cores shared by hyper-threads, or a virtual machine's CPUs, give
less than N), and :func:`memory_capacity`, the same for a stream over arrays larger than the processor's caches
(N processes share the memory's bandwidth, so work bound by memory gives less than its CPUs). And a third, from the
runs themselves: :func:`schedule_capacity`, the speed-up that N workers would reach if every scene took as long as in
the reference run, each worker's first scene its compilation's extra time too, and the start-up and the end cost
what they cost the reference run: what the fixed costs and the share of scenes per worker allow whatever the
machine.
"""

from __future__ import annotations

import heapq
import multiprocessing
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from eos_pomdp.errors import ConfigError

#: Differences listed per run in the result (the comparison counts them all).
SHOWN_DIFFERENCES = 5
#: Iterations of :func:`cpu_capacity`'s loop (about a second of one CPU).
CAPACITY_ROUNDS = 10_000_000
#: Passes of :func:`memory_capacity`'s stream (3.3 s alone on one of the GPU machine's CPUs), over arrays of
#: :data:`STREAM_FLOATS`.
STREAM_PASSES = 120
#: Floats in each of the stream's three arrays: 64 MB each, beyond a server's last-level cache.
STREAM_FLOATS = 16_000_000

_barrier = None


def _hold(barrier) -> None:
    global _barrier
    _barrier = barrier


def _loop(rounds: int) -> float:
    """Seconds this process takes for ``rounds`` steps of integer arithmetic, timed from when every process of the
    pool is ready (so that they run at once)."""
    _barrier.wait()
    start = time.perf_counter()
    total = 0
    for i in range(rounds):
        total += i * i % 7
    return time.perf_counter() - start


def _stream(passes: int) -> float:
    """Seconds this process takes for ``passes`` sums of two arrays of :data:`STREAM_FLOATS` into a third (numpy, one
    thread), timed like :func:`_loop`."""
    import numpy as np

    a = np.ones(STREAM_FLOATS, np.float32)
    b, c = np.ones_like(a), np.zeros_like(a)
    _barrier.wait()
    start = time.perf_counter()
    for _ in range(passes):
        np.add(a, b, out=c)
    return time.perf_counter() - start


def _capacity(work, counts, amount: int) -> dict[int, float]:
    """For each N of ``counts``: N fresh processes run ``work(amount)`` at once; N × (its time alone) / (the slowest
    of the N)."""
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold JAX's threads

    def slowest(n: int) -> float:
        with ctx.Pool(n, initializer=_hold, initargs=(ctx.Barrier(n),)) as pool:
            return max(pool.map(work, [amount] * n, chunksize=1))

    alone = slowest(1)
    return {n: n * alone / slowest(n) for n in counts}


def cpu_capacity(counts, rounds: int = CAPACITY_ROUNDS) -> dict[int, float]:
    """For each N of ``counts``: N fresh processes run the same CPU-bound loop at once; N × (its time alone) / (the
    slowest of the N) is the speed-up that N independent workers can reach on this machine at best."""
    return _capacity(_loop, counts, rounds)


def memory_capacity(counts, passes: int = STREAM_PASSES) -> dict[int, float]:
    """As :func:`cpu_capacity`, for a stream over arrays larger than the caches: the speed-up that N independent
    workers bound by the memory's bandwidth can reach on this machine at best."""
    return _capacity(_stream, counts, passes)


def schedule_capacity(durations: list[float], fixed: float, workers: int) -> float:
    """The speed-up over one worker that ``workers`` workers reach when the scenes take ``durations`` (seconds, in
    the order they are handed out; the first one cold, as it is in a one-worker run) and the run's start-up and end
    take ``fixed`` seconds: each worker's first scene takes the first scene's extra time over the median of the
    others (compilations and imports loaded in every worker), each later scene goes to the worker free first (as
    :func:`~eos_pomdp.bench.distributed.map_scenes` hands them out), and nothing slows a scene down."""
    if not durations or workers < 1:
        raise ConfigError(f"want scene durations and workers >= 1, got {len(durations)} and {workers}")
    cold = max(0.0, durations[0] - float(np.median(durations[1:]))) if len(durations) > 1 else 0.0
    free = [0.0] * workers  # when each worker is next free
    for i, d in enumerate(durations):
        start = heapq.heappop(free)
        heapq.heappush(free, start + d + (cold if 0 < i < workers else 0.0))
    return (fixed + sum(durations)) / (fixed + max(free))


def _run_timing(rows: list[dict], started: float, seconds: float) -> dict:
    """When a run's first scene began after its call (``startup_seconds``), how long its scenes took
    (``scene_seconds``, in the order they were handed out) and how long the run went on after its last one ended
    (``end_seconds``), from the rows' ``start_time`` and ``scene_seconds``."""
    ok = sorted((r for r in rows if "start_time" in r), key=lambda r: r["scene"])
    if not ok:
        return {"startup_seconds": None, "end_seconds": None, "scene_seconds": []}
    first = min(r["start_time"] for r in ok)
    last = max(r["start_time"] + r["scene_seconds"] for r in ok)
    return {"startup_seconds": first - started, "end_seconds": started + seconds - last,
            "scene_seconds": [r["scene_seconds"] for r in ok]}


def cpu_model() -> str:
    """The processor's name (Linux's ``/proc/cpuinfo``), else the machine's architecture."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine() or "unknown"


def run_bench_scaling(workers: tuple[int, ...] = (1, 4, 8, 16), *, scenes: int = 32, seed: int = 0, steps: int = 3,
                      methods: tuple[str, ...] = ("eos",), width: int = 320, height: int = 240,
                      warmup: bool = True, runs_dir: str | Path | None = None, progress: bool = True) -> dict:
    """Time ``bench embodied`` (``scenes``, ``seed``, ``steps``, ``methods``, ``width`` × ``height``) once per count
    of ``workers`` (0: in this process, without Ray), in the order given, after a warm-up run with the most workers
    (``warmup``). ``runs_dir``: where each run's result file and per-scene rows go (``workers{N}.json``, ``.jsonl``;
    default: a temporary folder, removed). Returns ``{"scenes", "seed", "steps", "methods", "cpus", "machine",
    "warmup_seconds", "reference_workers" (the fewest), "identical" (every run's rows equal the reference's),
    "runs": [{"workers", "wall_seconds", "speedup" (the reference's wall time over this one's), "efficiency"
    (speed-up per worker), "scenes", "failed", "compilations", "cpu_capacity", "memory_capacity"
    (:func:`cpu_capacity` and :func:`memory_capacity` of as many processes; None for 0), "schedule_capacity"
    (:func:`schedule_capacity` of the reference run's scenes and fixed seconds), "startup_seconds" (from the call
    to its first scene's start), "end_seconds" (from its last scene's end to the summary), "scene_seconds_total",
    "identical", "differences" (the first few), "differ" (how many values differ)}]}``.
    Raises :class:`ConfigError` for no counts, a repeated or negative count."""
    if not workers or len(set(workers)) != len(workers) or min(workers) < 0:
        raise ConfigError(f"want distinct worker counts >= 0 (0: this process, without Ray), got {list(workers)}")
    if runs_dir is None:
        with tempfile.TemporaryDirectory(prefix="eos_scaling_") as tmp:
            return run_bench_scaling(workers, scenes=scenes, seed=seed, steps=steps, methods=methods, width=width,
                                     height=height, warmup=warmup, runs_dir=tmp, progress=progress)
    from eos_pomdp.bench.compare import compare
    from eos_pomdp.bench.embodied import run_bench_embodied
    from eos_pomdp.bench.results import jsonl_path, read_rows

    runs_dir = Path(runs_dir)

    def timed(n: int, name: str) -> tuple[float, dict, Path, dict]:
        path = runs_dir / f"{name}.json"
        started, start = time.time(), time.perf_counter()
        result = run_bench_embodied(scenes=scenes, seed=seed, steps=steps, methods=tuple(methods), json_out=path,
                                    progress=progress, width=width, height=height, workers=n)
        seconds = time.perf_counter() - start
        print(f"{name}: {n} worker(s), {seconds:.1f} s", flush=True)  # a run cut off later still leaves this
        return seconds, result, path, _run_timing(read_rows(jsonl_path(path))[1], started, seconds)

    counts = [n for n in workers if n >= 1]
    capacity, memory = cpu_capacity(counts), memory_capacity(counts)
    warmup_seconds = timed(max(workers), "warmup")[0] if warmup else None
    timings = {n: timed(n, f"workers{n}") for n in workers}
    reference = min(workers)
    base_seconds, _, base_path, base_timing = timings[reference]
    base_fixed = (None if base_timing["startup_seconds"] is None  # clocks of other machines may disagree a little
                  else max(0.0, base_timing["startup_seconds"]) + max(0.0, base_timing["end_seconds"]))
    runs = []
    for n, (seconds, result, path, timing) in timings.items():
        comparison = compare(base_path, path)
        speedup = base_seconds / seconds
        runs.append({"workers": n, "wall_seconds": seconds, "speedup": speedup,
                     "efficiency": speedup / max(n, 1), "scenes": result["scenes"], "failed": len(result["failed"]),
                     "compilations": result["compilations"]["total"], "cpu_capacity": capacity.get(n),
                     "memory_capacity": memory.get(n),
                     "schedule_capacity": (None if base_fixed is None or n < 1 else
                                           schedule_capacity(base_timing["scene_seconds"], base_fixed, n)),
                     "startup_seconds": timing["startup_seconds"], "end_seconds": timing["end_seconds"],
                     "scene_seconds_total": sum(timing["scene_seconds"]),
                     "identical": comparison.identical,
                     "differ": len(comparison.differences),
                     "differences": comparison.differences[:SHOWN_DIFFERENCES]})
    out = {"benchmark": "scaling", "scenes": scenes, "seed": seed, "steps": steps, "methods": list(methods),
           "cpus": os.cpu_count(), "machine": cpu_model(),
           "warmup_seconds": warmup_seconds, "reference_workers": reference,
           "identical": all(r["identical"] for r in runs), "runs": runs}
    print(format_scaling(out))
    return out


def format_scaling(result: dict) -> str:
    """The scaling run as a table: workers, wall time, speed-up, efficiency, and whether the rows matched."""
    lines = [f"scaling of bench embodied: {result['scenes']} scenes, methods {','.join(result['methods'])}, "
             f"{result['cpus']} CPUs; speed-up against {result['reference_workers']} worker(s)",
             f"{'workers':>8} {'wall s':>8} {'start s':>8} {'speed-up':>9} {'efficiency':>11} {'CPU ceiling':>12} "
             f"{'memory ceiling':>15} {'schedule ceiling':>17}  rows"]
    for r in result["runs"]:
        same = "identical" if r["identical"] else f"{r['differ']} values differ"
        failed = f", {r['failed']} failed" if r["failed"] else ""
        cpu, memory, schedule = ("" if r.get(key) is None else f"{r[key]:.1f}×"
                                 for key in ("cpu_capacity", "memory_capacity", "schedule_capacity"))
        start = "" if r.get("startup_seconds") is None else f"{r['startup_seconds']:.1f}"
        lines.append(f"{r['workers']:>8} {r['wall_seconds']:>8.1f} {start:>8} {r['speedup']:>8.2f}× "
                     f"{r['efficiency']:>11.2f} {cpu:>12} {memory:>15} {schedule:>17}  {same}{failed}")
    return "\n".join(lines)


#: The ceilings of a scaling run as :func:`speedup_curve` labels them: result key → label.
CEILINGS = {"cpu_capacity": "ceiling: as many CPU-bound processes at once",
            "memory_capacity": "ceiling: as many streams over memory at once",
            "schedule_capacity": "ceiling: the scenes' own times, the start-up and each worker's first scene"}


def speedup_curve(result: dict) -> tuple[list[int], list[float], dict[str, list[float]]]:
    """(worker counts, speed-ups, {label: ceiling per count}) of a scaling run's Ray runs (one worker or more), by
    worker count; a ceiling the result lacks (a file written before it was measured) is left out."""
    runs = sorted((r for r in result["runs"] if r["workers"] >= 1), key=lambda r: r["workers"])
    ceilings = {label: [r[key] for r in runs] for key, label in CEILINGS.items()
                if all(r.get(key) is not None for r in runs)}
    return [r["workers"] for r in runs], [r["speedup"] for r in runs], ceilings


__all__ = ["CEILINGS", "cpu_capacity", "cpu_model", "format_scaling", "memory_capacity", "run_bench_scaling",
           "schedule_capacity", "speedup_curve"]
