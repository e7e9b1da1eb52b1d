"""Batch benchmark: the 64 point lights of one level baked serially, with ``--jobs 2``, on a 2-worker Dask
``LocalCluster`` and on a ``dask scheduler`` + two ``dask worker`` processes that this script starts.

Scene: zdm2.obj (a Cube 2 level, 70,691 triangles) with 64 point lights on an 8 × 8 grid under its
ceiling, default options (cull + clamp). The prepared scene is made once and shared by every run; each
configuration bakes all 64 lights (``svgeom.parallel.bake_lights``), three times, and the median wall time
is reported with the speed-up over the serial median — and over a serial run with one kernel thread, the
work that the parallel runs divide among their single-threaded workers (the serial bake already runs its
compiled kernels on every core). Start-up is reported apart: the worker pool's start and the prepared
scene's transfer are inside the ``--jobs`` time (they are what a user waits for; ``start s`` is a 2-light
bake's), the clusters' own start is not (a cluster is started once for many bakes). The Dask overhead per task is
measured with 200 trivial tasks. Every configuration's volumes must equal the serial ones byte for byte.
A diagnosis follows: a light's time measured inside a Dask worker, and two plain processes each baking
half the lights side by side against one alone (does the machine itself scale?).

Run: ``.venv/bin/python bench/batch.py`` (``--repeats N``). Prints a table, writes
``bench/results/batch.json``. This machine is shared and noisy: medians.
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


def file_bytes(prepared, volumes) -> bytes:
    return b"".join(bytes(chunk) for chunk in _encode(bake_of(prepared, volumes)))


def timed(function, repeats: int):
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), times, result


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


def half_in_this_process(first: int) -> None:
    """``--half K``: bake lights K, K+2, K+4, ... (32 of the 64) with one kernel thread, print seconds:
    two of these side by side show whether two lone processes scale on this machine."""
    prepared = prepare([ROOT / "data/meshes/zdm2.obj"], BakeOptions())
    lights = grid_lights(prepared.scene.vertices)[first::2]
    numba.set_num_threads(1)
    bake_light_parts(prepared, lights[0])
    time.sleep(2.0)  # let the other process finish preparing too
    started = time.perf_counter()
    for light in lights:
        bake_light_parts(prepared, light)
    print(f"{time.perf_counter() - started:.3f}")


def side_by_side() -> dict:
    """Two plain processes (``--half 0`` and ``--half 1``) at once, and one alone."""
    command = [sys.executable, __file__, "--half"]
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
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--half", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.half is not None:
        half_in_this_process(args.half)
        return
    started = time.perf_counter()
    prepared = prepare([ROOT / "data/meshes/zdm2.obj"], BakeOptions())
    prepare_s = time.perf_counter() - started
    lights = grid_lights(prepared.scene.vertices)
    results = {}

    serial_s, serial_times, volumes = timed(lambda: bake_lights(prepared, lights, jobs=1), args.repeats)
    expected = file_bytes(prepared, volumes)
    results["serial"] = {"median_s": serial_s, "times_s": serial_times, "identical": True}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # the per-light work of one worker: what the parallel runs divide among workers
    one_s, one_times, volumes = timed(lambda: bake_lights(prepared, lights, jobs=1), args.repeats)
    numba.set_num_threads(threads)
    results["serial_1_thread"] = {"median_s": one_s, "times_s": one_times,
                                  "identical": file_bytes(prepared, volumes) == expected}
    jobs_s, jobs_times, volumes = timed(lambda: bake_lights(prepared, lights, jobs=2), args.repeats)
    start_s, _, _ = timed(lambda: bake_lights(prepared, lights[:2], jobs=2), args.repeats)
    results["jobs2"] = {"median_s": jobs_s, "times_s": jobs_times, "start_s": start_s,
                        "identical": file_bytes(prepared, volumes) == expected}

    started = time.perf_counter()
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    local_start = time.perf_counter() - started
    with Client(cluster) as client:
        overhead = task_overhead(client)
        local_s, local_times, volumes = timed(
            lambda: bake_lights(prepared, lights, scheduler=cluster.scheduler_address), args.repeats)
    worker_light_s = in_worker_times(cluster, prepared, lights)
    cluster.close()
    results["local_cluster"] = {"median_s": local_s, "times_s": local_times, "start_s": local_start,
                                "task_overhead_ms": overhead * 1e3,
                                "in_worker_light_ms_median": statistics.median(worker_light_s) * 1e3,
                                "identical": file_bytes(prepared, volumes) == expected}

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
        cli_s, cli_times, volumes = timed(lambda: bake_lights(prepared, lights, scheduler=address), args.repeats)
    finally:
        for process in (workers, scheduler):
            process.terminate()
            process.wait(timeout=30)
    results["dask_cli"] = {"median_s": cli_s, "times_s": cli_times, "start_s": cli_start,
                           "task_overhead_ms": cli_overhead * 1e3,
                           "identical": file_bytes(prepared, volumes) == expected}

    names = {"serial": f"serial (jobs 1, {threads} kernel threads)", "serial_1_thread": "serial, 1 kernel thread",
             "jobs2": "--jobs 2", "local_cluster": "Dask LocalCluster, 2 workers",
             "dask_cli": "dask scheduler + 2 dask workers"}
    print(f"zdm2.obj, {len(prepared.scene.faces)} triangles, {len(lights)} point lights, default options; "
          f"prepare {prepare_s:.2f} s (once); {available_cores()} cores; medians of {args.repeats}")
    print(f"{'configuration':38s}{'wall s':>9s}{'speed-up':>10s}{'vs 1 thread':>12s}{'per light ms':>14s}"
          f"{'task ms':>9s}{'start s':>9s}{'same file':>11s}")
    for key, name in names.items():
        entry = results[key]
        entry["speedup"] = serial_s / entry["median_s"]
        entry["speedup_vs_1_thread"] = one_s / entry["median_s"]
        print(f"{name:38s}{entry['median_s']:9.2f}{entry['speedup']:9.2f}x{entry['speedup_vs_1_thread']:11.2f}x"
              f"{entry['median_s'] / len(lights) * 1e3:14.1f}"
              f"{entry.get('task_overhead_ms', float('nan')):9.2f}{entry.get('start_s', float('nan')):9.2f}"
              f"{str(entry['identical']):>11s}")
    pair = side_by_side()
    in_worker = results["local_cluster"]["in_worker_light_ms_median"]
    print(f"diagnosis: a light inside a LocalCluster worker {in_worker:.1f} ms (median, in the task); "
          f"32 lights in one lone process {pair['alone_s']:.2f} s, two such processes "
          f"side by side {pair['together_s'][0]:.2f} s and {pair['together_s'][1]:.2f} s")
    results["side_by_side"] = pair
    out = ROOT / "bench/results/batch.json"
    out.write_text(json.dumps({"machine": {"cores": available_cores(), "python": platform.python_version()},
                               "scene": "zdm2.obj", "triangles": int(len(prepared.scene.faces)),
                               "lights": len(lights), "prepare_s": prepare_s, "repeats": args.repeats,
                               "results": results}, indent=1))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
