"""The lights of one prepared scene, baked in parallel: worker processes on this machine (``jobs``) or the
workers of a Dask cluster (``scheduler``). Each light is ``bake_light`` on the shared prepared scene (one
task each in worker processes, a few to a task on Dask: ``light_groups``); the results come back as their
per-light parts only (silhouette edges, bitsets, planes, statistics: what the file stores) and are put
together with the scene's own arrays, so the bake equals the serial one byte for byte.

Sharing the prepared scene: worker processes are forked from this one, so they share it (and every
module and kernel already loaded) copy-on-write: nothing is sent but each light and its parts. A forked
worker cannot start numba's OpenMP threads again (GNU OpenMP does not survive a fork, and the kernels may
have started it here), so it runs each threaded kernel as its one-thread twin
(``kernels.run_in_one_thread``): ``jobs`` workers use ``jobs`` cores. A Dask worker, a process of its
own, receives the prepared scene once (scattered to every worker), never once per light.
"""

import multiprocessing
import os
import signal
import sys
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import nullcontext

import numpy as np

from . import compiled
from .bake import Progress, bake_light
from .bakefile import pack_bits, runs_multiplicity, side_runs, unpack_bits
from .errors import BadInput, WorkerLost
from .lights import Light
from .memory import keep_freed_memory
from .prepared import PreparedScene
from .volumes import Volume

#: The per-light fields of a ``Volume`` sent as they are — with the silhouette and the bitsets, packed
#: below, everything but the scene's arrays it shares.
PLAIN_PARTS = ("light", "has_caps", "stats", "clamp_planes", "near_planes", "reach")

#: ``jobs=None`` bakes the first lights in this process and uses worker processes for the rest only when
#: those would take at least this long serially (the second light's time — the first pays the kernels'
#: first calls — times the lights left). Below it the workers' start (a fork each, then loading the
#: kernels' one-thread twins: 0.18–0.34 s for a 2-light ``--jobs 2`` bake in ``bench/batch.py`` runs) costs
#: about what two workers save on 2 cores, where they were at best ~1.3x the serial bake.
PARALLEL_MIN_SECONDS = 0.5

#: ``jobs=None`` uses worker processes only with at least this many cores: on 2, the serial bake's kernels
#: already use both (1.12–1.32x over one thread), and the parallel configurations gained nothing or
#: little over it in ``bench/batch.py`` (zdm2's 64 lights: ``--jobs 2`` 0.79x, Dask 0.89–0.97x; the
#: 2,000-object level: ``--jobs 2`` 1.08x, Dask 1.01–1.07x).
MIN_PARALLEL_CORES = 3

#: A bake of a scene below ``compiled.MIN_TRIANGLES`` uses the numpy references (loading numba and the
#: kernels costs ~1 s) — unless it culls or clamps for at least this many (objects² × lights): the
#: references' culling grows with the objects squared (26 / 176 / 652 ms a light on generated levels of
#: 30 / 100 / 200 objects, 7k–41k triangles, against 0.7 / 1.5 / 2.2 ms compiled: ~16 µs an object pair,
#: so from about this many the kernels' second of loading pays). Decided from the scene and the lights,
#: not from timings, so that the same bake gives the same file on any machine.
KERNEL_PAIR_LIGHTS = 60_000


def volume_parts(volume: Volume) -> dict:
    """What crosses a process boundary for one light, packed as the file packs it (edges as u4,
    multiplicities as runs, bitsets as bits): a few hundred kilobytes for a 70k-triangle level."""
    return {**{name: getattr(volume, name) for name in PLAIN_PARTS},
            "side_edges": volume.side_edges.astype(np.uint32),
            "side_runs": side_runs(volume.side_multiplicity),
            "casting": pack_bits(volume.casting), "flipped": pack_bits(volume.flipped)}


def volume_from_parts(parts: dict, prepared: PreparedScene) -> Volume:
    scene = prepared.scene
    count = len(scene.faces)
    geometry = prepared.geometry
    return Volume(vertices=scene.vertices, faces=scene.faces, vertex_objects=geometry.vertex_objects,
                  face_objects=geometry.face_objects,
                  side_edges=parts["side_edges"].astype(np.int64),
                  side_multiplicity=runs_multiplicity(parts["side_runs"]),
                  casting=unpack_bits(parts["casting"], count), flipped=unpack_bits(parts["flipped"], count),
                  **{name: parts[name] for name in PLAIN_PARTS})


def bake_light_parts(prepared: PreparedScene, light, threads: int | None = None) -> dict:
    """``bake_light``, returning only the light's own parts (what crosses a process boundary). ``threads``:
    the compiled kernels' thread count for this call (a Dask task runs with one: its worker's other threads
    and processes have the other cores, and more threads than cores make OpenMP's spinning threads slow
    every worker down)."""
    keep_freed_memory()  # once per process: every light after the first reuses the memory it freed
    if threads is not None and compiled.wanted(len(prepared.scene.faces)):
        import numba  # noqa: PLC0415  (already loaded wherever the kernels run)

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    return volume_parts(bake_light(prepared, light))


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: What forked workers inherit from the process that forks them: the prepared scene of the bake at hand.
_inherited: dict = {}


def _become_worker() -> None:
    """Worker-process initializer (after the fork): run the kernels in one thread each, as twins; take
    the default SIGTERM (the CLI's handler turns it into an exit that a worker would report back instead
    of dying, and the pool, which terminates its workers when one is lost, would wait for it forever) and
    ignore Ctrl-C (the parent decides: it cancels the lights not started and waits for the running ones)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if "svgeom.kernels" in sys.modules:
        sys.modules["svgeom.kernels"].run_in_one_thread()


def _bake_inherited(index: int, light: Light) -> tuple[int, dict]:
    return index, bake_light_parts(_inherited["prepared"], light)


def bake_lights(prepared: PreparedScene, lights: Sequence, jobs: int | None = None, scheduler: str | None = None,
                progress: Progress | None = None) -> list[Volume]:
    """Every light's volume, in order: serially for ``jobs=1`` (or one light), in ``jobs`` worker processes,
    or on the Dask cluster at ``scheduler`` (``tcp://HOST:PORT``). ``jobs=None``: the first two lights
    here, then, given ``MIN_PARALLEL_CORES``, every core for the rest if they would take at least
    ``PARALLEL_MIN_SECONDS`` serially, else serially on. A scene small enough for the numpy references
    takes the kernels if its culling would pay for them (``KERNEL_PAIR_LIGHTS``: many objects, lights)."""
    report = progress or (lambda stage, done, total: None)
    lights = [Light.parse(light) for light in lights]
    if scheduler is not None:
        parts = _on_dask(prepared, lights, scheduler, report)
    else:
        if jobs is not None and jobs < 1:
            raise BadInput(f"--jobs {jobs}: must be at least 1")
        parts = []
        with _kernels_if_they_pay(prepared, len(lights)):
            if jobs is None:
                jobs = _measured_jobs(prepared, lights, parts, report)
            rest = lights[len(parts):]
            workers = min(jobs, len(rest))
            if workers <= 1:
                _bake_here(prepared, rest, parts, len(lights), report)
            else:
                parts += _in_processes(prepared, rest, workers,
                                       lambda stage, done, total: report(stage, len(parts) + done, len(lights)))
    report("lights", len(lights), len(lights))
    return [volume_from_parts(part, prepared) for part in parts]


def _kernels_if_they_pay(prepared, lights: int):
    """A context in which the bake's steps take the kernels if ``kernels_pay`` says so (else nothing)."""
    return compiled.for_scene(compiled.MIN_TRIANGLES) if kernels_pay(prepared, lights) else nullcontext()


def kernels_pay(prepared, lights: int) -> bool:
    """Whether a scene the references would bake (``compiled.wanted``; ``policy`` "auto") culls or clamps
    enough object pairs for its ``lights`` lights to pay for loading the kernels (``KERNEL_PAIR_LIGHTS``):
    asked of the whole bake, wherever its lights run, since the kernels' clamp planes may differ from the
    references' in the last bits."""
    options, objects = prepared.options, len(prepared.geometry.boxes)
    return (compiled.policy == "auto" and not compiled.wanted(len(prepared.scene.faces))
            and (options.cull or options.clamp) and objects * objects * lights >= KERNEL_PAIR_LIGHTS)


def _measured_jobs(prepared, lights, parts: list, report) -> int:
    """``jobs=None``: bake the first two lights here (appending their parts to ``parts``) and say how many
    processes the rest want — every core if, at the second light's pace, they would take at least
    ``PARALLEL_MIN_SECONDS`` serially; else 1."""
    cores = available_cores()
    if cores < MIN_PARALLEL_CORES or len(lights) < 3:
        return 1
    pace = _bake_here(prepared, lights[:2], parts, len(lights), report)
    return cores if pace * (len(lights) - 2) >= PARALLEL_MIN_SECONDS else 1


def _bake_here(prepared, lights, parts: list, total: int, report) -> float:
    """Bake ``lights`` in this process, appending their parts to ``parts`` (of ``total`` lights in all);
    the seconds the last one took."""
    seconds = 0.0
    for light in lights:
        report("lights", len(parts), total)
        started = time.perf_counter()
        parts.append(bake_light_parts(prepared, light))
        seconds = time.perf_counter() - started
    return seconds


def _in_processes(prepared, lights, jobs, report) -> list[dict]:
    """The lights over ``jobs`` cores: ``jobs - 1`` forked workers, and this process, which bakes lights too
    (its kernels on one thread) instead of waiting for them — from the end of the list, while the workers
    get them from the front, two at a time each (submitted as they finish: a light submitted to the pool
    cannot be taken back, as cancelling one breaks CPython 3.11's pool when a worker dies). This process
    needs no start, so the workers' own (a fork, then loading the kernels' twins) overlaps its first
    lights."""
    parts = [None] * len(lights)
    _inherited["prepared"] = prepared
    workers = jobs - 1
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"), initializer=_become_worker)
    threads = _kernel_threads(1)
    front, back, done, running = 0, len(lights), 0, {}
    try:
        while front < back or running:
            while front < back and len(running) < 2 * workers:
                with warnings.catch_warnings():
                    # CPython >= 3.12 warns of a fork while other threads run: here only OpenMP's idle threads,
                    # which hold nothing the workers need (they never enter OpenMP: ``_become_worker``)
                    warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
                    running[pool.submit(_bake_inherited, front, lights[front])] = front
                front += 1
            if front < back:
                back -= 1
                parts[back] = bake_light_parts(prepared, lights[back])
                finished = [future for future in running if future.done()]
                done += 1
            else:
                finished = [next(as_completed(running))]
            for future in finished:
                index, part = future.result()  # a light's BadInput or CertificateError surfaces here
                parts[index] = part
                del running[future]
            done += len(finished)
            report("lights", done, len(lights))
    except BrokenProcessPool:
        raise WorkerLost(f"a --jobs worker process died before its lights were baked (killed, or out of "
                         f"memory?): {len(lights)} lights on {len(prepared.scene.faces)} triangles") from None
    finally:
        _kernel_threads(threads)
        pool.shutdown(wait=True, cancel_futures=True)  # after an error: the lights not started are dropped
        _inherited.clear()
    return parts


def _kernel_threads(count: int | None) -> int | None:
    """Set the compiled kernels' thread count in this process (None: leave it); returns the one before (None
    where the kernels are not loaded, when there is nothing to set)."""
    if count is None or "numba" not in sys.modules or "svgeom.kernels" not in sys.modules:
        return None
    import numba  # noqa: PLC0415  (loaded already: see above)

    before = numba.get_num_threads()
    numba.set_num_threads(count)
    return before


def dask_client(scheduler: str, timeout_s: float = 5.0):
    """A ``distributed.Client`` of the scheduler at ``scheduler``; one line when nothing answers there."""
    try:
        from distributed import Client  # noqa: PLC0415  (Dask loads only for a cluster bake)
    except ImportError:
        raise BadInput("a Dask cluster needs dask and distributed (pip install 'dask[distributed]')") from None
    try:
        return Client(scheduler, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BadInput(f"--scheduler {scheduler}: no Dask scheduler answers there ({message})") from None


def task_slots(client) -> int:
    """How many tasks the cluster of ``client`` runs at once: its workers' threads together (0 while no
    worker has joined)."""
    return sum(client.nthreads().values())


#: Dask tasks per worker thread that a bake's lights are grouped into: enough for the workers to balance an
#: uneven load, few enough that Dask's cost per task (a few milliseconds of scheduling, transfer and the
#: worker's own bookkeeping, beside lights of 10–20 ms) does not dominate.
TASKS_PER_WORKER = 8


def light_groups(count: int, slots: int) -> list[range]:
    """The lights' indices grouped into Dask tasks, in order: up to ``TASKS_PER_WORKER`` per task slot
    (``task_slots``: 64 lights on 2 one-thread workers are 16 tasks of 4; 2 lights, a task each;
    ``bench/batch.py`` measures both). With no worker there yet (a cluster still starting, or adaptive),
    one light per task, so that the workers that join can share them all."""
    size = 1 if slots < 1 else max(1, -(-count // (TASKS_PER_WORKER * slots)))
    return [range(start, min(start + size, count)) for start in range(0, count, size)]


def bake_light_group(prepared: PreparedScene, lights: Sequence, threads: int | None = None,
                     bake_lights: int | None = None) -> list[dict]:
    """``bake_light_parts`` for each of ``lights``, some of the ``bake_lights`` of their bake (default:
    these alone): one Dask task. The kernels run where they would for the whole bake (``kernels_pay``),
    so a bake gives the same file on a cluster as here."""
    with _kernels_if_they_pay(prepared, len(lights) if bake_lights is None else bake_lights):
        return [bake_light_parts(prepared, light, threads) for light in lights]


def _on_dask(prepared, lights, scheduler, report) -> list[dict]:
    from distributed import as_completed as dask_completed  # noqa: PLC0415  (Dask loads only for --scheduler)

    client = dask_client(scheduler)
    try:
        shared = client.scatter(prepared, broadcast=True, hash=False)
        groups = light_groups(len(lights), task_slots(client))
        # one kernel thread per task: Dask workers run one task per thread (docs/BATCH.md: --nthreads 1)
        futures = {client.submit(bake_light_group, shared, [lights[i] for i in group], 1, len(lights), pure=False):
                   group for group in groups}
        parts, done = [None] * len(lights), 0
        for future in dask_completed(futures):
            for index, part in zip(futures[future], future.result()):
                parts[index] = part
            done += len(futures[future])
            report("lights", done, len(lights))
        return parts
    finally:
        client.close()
