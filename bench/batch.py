"""Batch benchmark: the 64 point lights of one level baked serially, with ``--jobs 2``, on a 2-worker Dask
``LocalCluster`` and on a ``dask scheduler`` + two ``dask worker`` processes that this script starts.

Scene: zdm2.obj (a Cube 2 level, 70,691 triangles) with 64 point lights on an 8 × 8 grid under its ceiling,
default options (cull + clamp). The prepared scene is made once and shared by every run; each configuration
bakes all 64 lights (``svgeom.parallel.bake_lights``), once to warm up and then five times, taking turns
with the serial bake (with 2 and with 1 kernel thread) in three phases: alone (``--jobs 2``), with the
``dask`` CLI cluster up, with the ``LocalCluster`` up (an idle cluster can slow the serial bake too — a
LocalCluster's scheduler runs in this process —, so each configuration is compared with the serial runs of
its own phase; the table's serial column shows them). Reported: the median wall time, its speed-up over the
serial median and over a serial run with one kernel thread — the work that the parallel runs divide among
their single-threaded workers (the serial bake already runs its compiled kernels on every core). Start-up:
the workers' start (forked, they share the prepared scene; each loads the kernels' one-thread twins from the
cache) is inside the ``--jobs`` time (it is what a user waits for; ``start s`` is a 2-light bake's); the
clusters' own start is not (a cluster is started once for many bakes), the prepared scene's transfer to the
Dask workers is. The Dask overhead per task is measured with 200 trivial tasks; a cluster bake groups the
lights into tasks of several (``parallel.light_groups``), and the same bake with one light per task is
measured beside it. Every configuration's volumes must equal the serial ones byte for byte.
A diagnosis follows: a light's time measured inside a Dask worker, and two plain processes each baking
half the lights side by side against one alone (does the machine itself scale?).

Run: ``.venv/bin/python bench/batch.py`` (``--repeats N``; ``--scene level2000``: ``bench/perlight.py``'s
generated level of 2,000 objects instead, 437,024 triangles, 64 point lights on a grid above it). Prints a
table, writes ``bench/results/batch.json`` (``batch-level2000.json``). This machine is shared and noisy: medians.
"""

import argparse
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
from distributed import Client, LocalCluster

from svgeom import parallel
from svgeom.bake import bake_of
from svgeom.bakefile import _encode
from svgeom.options import BakeOptions
from svgeom.parallel import available_cores, bake_light_parts, bake_lights
from svgeom.prepared import prepare

ROOT = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).with_name("dask")


def grid_lights(vertices: np.ndarray, count: int = 64) -> list[tuple]:
    """``count`` point lights on a square grid at 80 % of the level's height, inside its footprint."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    side = int(round(np.sqrt(count)))
    xs = np.linspace(low[0], high[0], side + 2)[1:-1]
    zs = np.linspace(low[2], high[2], side + 2)[1:-1]
    y = low[1] + 0.8 * (high[1] - low[1])
    return [(float(x), float(y), float(z), 1.0) for x in xs for z in zs]


def level_grid_lights(side: float, count: int = 64) -> list[tuple]:
    """``count`` point lights on a square grid 6 units above a generated level's ground of ``side`` (z up),
    over its middle 80 %."""
    grid = np.linspace(-0.4 * side, 0.4 * side, int(round(np.sqrt(count))))
    return [(float(x), float(y), 6.0, 1.0) for x in grid for y in grid]


def scene(name: str):
    """(prepared scene, its 64 lights, a label) of ``--scene``: zdm2.obj, or ``bench/perlight.py``'s
    generated level of 2,000 objects (437,024 triangles: heavier lights, whose kernels use both cores)."""
    if name == "zdm2":
        prepared = prepare([ROOT / "data/meshes/zdm2.obj"], BakeOptions())
        return prepared, grid_lights(prepared.scene.vertices), "zdm2.obj"
    from perlight import level, level_side  # noqa: PLC0415  (trimesh's generated level, only for this scene)

    return (prepare(level(2000), BakeOptions()), level_grid_lights(level_side(2000)),
            "generated level of 2,000 objects")


def file_bytes(prepared, volumes) -> bytes:
    return b"".join(bytes(chunk) for chunk in _encode(bake_of(prepared, volumes)))


def interleaved(configurations: dict, repeats: int) -> tuple[dict, dict]:
    """Seconds per run of each configuration, and its last result: one warm-up run each (the clusters'
    workers load the kernels, forked workers their twins, the first time), then ``repeats`` rounds in
    which every configuration runs once, so that the machine's slow spells — it is shared — fall on all
    alike."""
    results = {name: run() for name, run in configurations.items()}
    times = {name: [] for name in configurations}
    for _ in range(repeats):
        for name, run in configurations.items():
            started = time.perf_counter()
            results[name] = run()
            times[name].append(time.perf_counter() - started)
    return times, results


def one_kernel_thread(run):
    """``run`` with the compiled kernels on one thread: the per-light work of one single-threaded worker."""
    def on_one_thread():
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            return run()
        finally:
            numba.set_num_threads(threads)
    return on_one_thread


def one_light_per_task(run):
    """``run`` with every light its own Dask task (``parallel.light_groups`` grouping off)."""
    def ungrouped():
        grouped, parallel.TASKS_PER_WORKER = parallel.TASKS_PER_WORKER, 10**9
        try:
            return run()
        finally:
            parallel.TASKS_PER_WORKER = grouped
    return ungrouped


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def task_overhead(client, count: int = 200) -> float:
    """Seconds per trivial task, submitted together and gathered (scheduling + transfer of a small result)."""
    client.gather(client.map(int, range(10), pure=False))  # warm
    started = time.perf_counter()
    client.gather(client.map(int, range(count), pure=False))
    return (time.perf_counter() - started) / count


def half_in_this_process(first: int, name: str) -> None:
    """``--half K``: bake lights K, K+2, K+4, ... (32 of the 64) with one kernel thread, print seconds:
    two of these side by side show whether two lone processes scale on this machine."""
    prepared, lights, _ = scene(name)
    lights = lights[first::2]
    numba.set_num_threads(1)
    bake_light_parts(prepared, lights[0])
    time.sleep(2.0)  # let the other process finish preparing too
    started = time.perf_counter()
    for light in lights:
        bake_light_parts(prepared, light)
    print(f"{time.perf_counter() - started:.3f}")


def side_by_side(name: str) -> dict:
    """Two plain processes (``--half 0`` and ``--half 1``) at once, and one alone."""
    command = [sys.executable, __file__, "--scene", name, "--half"]
    alone = float(subprocess.run(command + ["0"], capture_output=True, text=True, check=True).stdout)
    both = [subprocess.Popen(command + [str(k)], stdout=subprocess.PIPE, text=True) for k in (0, 1)]
    together = [float(p.communicate()[0]) for p in both]
    return {"alone_s": alone, "together_s": together}


def timed_light(prepared, light):
    started = time.perf_counter()
    bake_light_parts(prepared, light, 1)
    return time.perf_counter() - started


def in_worker_times(cluster, prepared, lights) -> list[float]:
    """Seconds each light took inside a Dask worker (measured in the task, transfers excluded)."""
    with Client(cluster) as client:
        shared = client.scatter(prepared, broadcast=True, hash=False)
        client.gather([client.submit(timed_light, shared, light, pure=False) for light in lights[:4]])  # warm
        return client.gather([client.submit(timed_light, shared, light, pure=False) for light in lights])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scene", choices=("zdm2", "level2000"), default="zdm2")
    parser.add_argument("--half", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.half is not None:
        half_in_this_process(args.half, args.scene)
        return
    started = time.perf_counter()
    prepared, lights, label = scene(args.scene)
    prepare_s = time.perf_counter() - started
    threads = numba.get_num_threads()
    serial = lambda: bake_lights(prepared, lights, jobs=1)  # noqa: E731  (a configuration, named like the others)
    baselines = {"serial": serial, "serial_1_thread": one_kernel_thread(serial)}
    runs = {}  # configuration: (times, result, the serial baselines' times beside it)

    def phase(configurations: dict) -> None:
        times, results = interleaved({**baselines, **configurations}, args.repeats)
        beside = {base: times[base] for base in baselines}
        for name in [*baselines, *configurations]:
            runs.setdefault(name, (times[name], results[name], beside))  # the baselines: from the first phase

    # nothing else running: the serial bake and --jobs 2
    phase({"jobs2": lambda: bake_lights(prepared, lights, jobs=2)})
    start_times, _ = interleaved({"jobs2": lambda: bake_lights(prepared, lights[:2], jobs=2)}, args.repeats)

    # a dask scheduler + two dask workers, processes of their own
    address = f"tcp://127.0.0.1:{free_port()}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL,
             "env": {**os.environ, "DASK_LOGGING__DISTRIBUTED": "error"}}
    started = time.perf_counter()
    scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                  "--no-dashboard"], **quiet)
    workers = subprocess.Popen([DASK, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                               **quiet)
    try:
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
            cli_start = time.perf_counter() - started
            cli_overhead = task_overhead(client)
        phase({"dask_cli": lambda: bake_lights(prepared, lights, scheduler=address)})
    finally:
        for process in (workers, scheduler):
            process.terminate()
            process.wait(timeout=30)

    # a LocalCluster: its scheduler runs in this process (an idle one slows this process's serial bake too)
    started = time.perf_counter()
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    local_start = time.perf_counter() - started
    try:
        with Client(cluster) as client:
            local_overhead = task_overhead(client)
        local = cluster.scheduler_address
        phase({"local_cluster": lambda: bake_lights(prepared, lights, scheduler=local),
               "local_cluster_per_light": one_light_per_task(lambda: bake_lights(prepared, lights, scheduler=local))})
        worker_light_s = in_worker_times(cluster, prepared, lights)
    finally:
        cluster.close()

    expected = file_bytes(prepared, runs["serial"][1])
    results = {}
    for name, (times, volumes, beside) in runs.items():
        serial_s, one_s = (statistics.median(beside[base]) for base in baselines)
        median = statistics.median(times)
        results[name] = {"median_s": median, "times_s": times, "identical": file_bytes(prepared, volumes) == expected,
                         "serial_beside_s": serial_s, "serial_1_thread_beside_s": one_s,
                         "speedup": serial_s / median, "speedup_vs_1_thread": one_s / median}
    results["jobs2"]["start_s"] = statistics.median(start_times["jobs2"])
    results["local_cluster"].update(start_s=local_start, task_overhead_ms=local_overhead * 1e3,
                                    in_worker_light_ms_median=statistics.median(worker_light_s) * 1e3)
    results["dask_cli"].update(start_s=cli_start, task_overhead_ms=cli_overhead * 1e3)

    names = {"serial": f"serial (jobs 1, {threads} kernel threads)", "serial_1_thread": "serial, 1 kernel thread",
             "jobs2": "--jobs 2", "dask_cli": "dask scheduler + 2 dask workers",
             "local_cluster": "Dask LocalCluster, 2 workers",
             "local_cluster_per_light": "  the same, one light per task"}
    print(f"{label}, {len(prepared.scene.faces)} triangles, {len(lights)} point lights, default options; "
          f"prepare {prepare_s:.2f} s (once); {available_cores()} cores; medians of {args.repeats}; each speed-up "
          "against the serial runs taking turns with it")
    print(f"{'configuration':38s}{'wall s':>9s}{'serial s':>10s}{'speed-up':>10s}{'vs 1 thread':>12s}"
          f"{'per light ms':>14s}{'task ms':>9s}{'start s':>9s}{'same file':>11s}")
    for key, name in names.items():
        entry = results[key]
        print(f"{name:38s}{entry['median_s']:9.2f}{entry['serial_beside_s']:10.2f}{entry['speedup']:9.2f}x"
              f"{entry['speedup_vs_1_thread']:11.2f}x{entry['median_s'] / len(lights) * 1e3:14.1f}"
              f"{entry.get('task_overhead_ms', float('nan')):9.2f}{entry.get('start_s', float('nan')):9.2f}"
              f"{str(entry['identical']):>11s}")
    pair = side_by_side(args.scene)
    in_worker = results["local_cluster"]["in_worker_light_ms_median"]
    print(f"diagnosis: a light inside a LocalCluster worker {in_worker:.1f} ms (median, in the task); "
          f"32 lights in one lone process {pair['alone_s']:.2f} s, two such processes "
          f"side by side {pair['together_s'][0]:.2f} s and {pair['together_s'][1]:.2f} s")
    results["side_by_side"] = pair
    out = ROOT / ("bench/results/batch.json" if args.scene == "zdm2" else f"bench/results/batch-{args.scene}.json")
    out.write_text(json.dumps({"machine": {"cores": available_cores(), "python": platform.python_version()},
                               "scene": label, "triangles": int(len(prepared.scene.faces)),
                               "lights": len(lights), "prepare_s": prepare_s, "repeats": args.repeats,
                               "results": results}, indent=1))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
