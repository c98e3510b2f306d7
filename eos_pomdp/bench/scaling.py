"""How the embodied benchmark's wall time shrinks with Ray workers (``eos-pomdp bench scaling``).

One run of :func:`~eos_pomdp.bench.embodied.run_bench_embodied` per worker count on the same scenes, each timed
from the call to its summary, Ray's start-up and shut-down included. A warm-up run first (with the most workers)
fills the persistent compilation cache for every shape bucket of the scenes, so that no timed run compiles what
another found in the cache. Every run's per-scene rows are compared with those of the run of the fewest workers
(:func:`~eos_pomdp.bench.compare.compare`: timings and compilation counts left out): the speed-up is only worth
reporting when the rows are the same. Beside it, two ceilings the machine sets: :func:`cpu_capacity`, the speed-up of
N processes running the same CPU-bound loop at once (cores shared by hyper-threads, or a virtual machine's CPUs, give
less than N), and :func:`memory_capacity`, the same for a stream over arrays larger than the processor's caches
(N processes share the memory's bandwidth, so work bound by memory gives less than its CPUs).
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import tempfile
import time
from pathlib import Path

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
    (:func:`cpu_capacity` and :func:`memory_capacity` of as many processes; None for 0), "identical",
    "differences" (the first few), "differ" (how many values differ)}]}``.
    Raises :class:`ConfigError` for no counts, a repeated or negative count."""
    if not workers or len(set(workers)) != len(workers) or min(workers) < 0:
        raise ConfigError(f"want distinct worker counts >= 0 (0: this process, without Ray), got {list(workers)}")
    if runs_dir is None:
        with tempfile.TemporaryDirectory(prefix="eos_scaling_") as tmp:
            return run_bench_scaling(workers, scenes=scenes, seed=seed, steps=steps, methods=methods, width=width,
                                     height=height, warmup=warmup, runs_dir=tmp, progress=progress)
    from eos_pomdp.bench.compare import compare
    from eos_pomdp.bench.embodied import run_bench_embodied

    runs_dir = Path(runs_dir)

    def timed(n: int, name: str) -> tuple[float, dict, Path]:
        path = runs_dir / f"{name}.json"
        start = time.perf_counter()
        result = run_bench_embodied(scenes=scenes, seed=seed, steps=steps, methods=tuple(methods), json_out=path,
                                    progress=progress, width=width, height=height, workers=n)
        seconds = time.perf_counter() - start
        print(f"{name}: {n} worker(s), {seconds:.1f} s", flush=True)  # a run cut off later still leaves this
        return seconds, result, path

    counts = [n for n in workers if n >= 1]
    capacity, memory = cpu_capacity(counts), memory_capacity(counts)
    warmup_seconds = timed(max(workers), "warmup")[0] if warmup else None
    timings = {n: timed(n, f"workers{n}") for n in workers}
    reference = min(workers)
    base_seconds, _, base_path = timings[reference]
    runs = []
    for n, (seconds, result, path) in timings.items():
        comparison = compare(base_path, path)
        speedup = base_seconds / seconds
        runs.append({"workers": n, "wall_seconds": seconds, "speedup": speedup,
                     "efficiency": speedup / max(n, 1), "scenes": result["scenes"], "failed": len(result["failed"]),
                     "compilations": result["compilations"]["total"], "cpu_capacity": capacity.get(n),
                     "memory_capacity": memory.get(n),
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
             f"{'workers':>8} {'wall s':>8} {'speed-up':>9} {'efficiency':>11} {'CPU ceiling':>12} "
             f"{'memory ceiling':>15}  rows"]
    for r in result["runs"]:
        same = "identical" if r["identical"] else f"{r['differ']} values differ"
        failed = f", {r['failed']} failed" if r["failed"] else ""
        cpu, memory = ("" if r.get(key) is None else f"{r[key]:.1f}×" for key in ("cpu_capacity", "memory_capacity"))
        lines.append(f"{r['workers']:>8} {r['wall_seconds']:>8.1f} {r['speedup']:>8.2f}× {r['efficiency']:>11.2f} "
                     f"{cpu:>12} {memory:>15}  {same}{failed}")
    return "\n".join(lines)


#: The ceilings of a scaling run as :func:`speedup_curve` labels them: result key → label.
CEILINGS = {"cpu_capacity": "ceiling: as many CPU-bound processes at once",
            "memory_capacity": "ceiling: as many streams over memory at once"}


def speedup_curve(result: dict) -> tuple[list[int], list[float], dict[str, list[float]]]:
    """(worker counts, speed-ups, {label: ceiling per count}) of a scaling run's Ray runs (one worker or more), by
    worker count; a ceiling the result lacks (a file written before it was measured) is left out."""
    runs = sorted((r for r in result["runs"] if r["workers"] >= 1), key=lambda r: r["workers"])
    ceilings = {label: [r[key] for r in runs] for key, label in CEILINGS.items()
                if all(r.get(key) is not None for r in runs)}
    return [r["workers"] for r in runs], [r["speedup"] for r in runs], ceilings


__all__ = ["CEILINGS", "cpu_capacity", "cpu_model", "format_scaling", "memory_capacity", "run_bench_scaling",
           "speedup_curve"]
