"""The lights of one prepared scene, baked in parallel: worker processes on this machine (``jobs``) or the
workers of a Dask cluster (``scheduler``). Each light is one task, ``bake_light`` on the shared prepared
scene; the results come back as their per-light parts only (silhouette edges, bitsets, planes, statistics:
what the file stores) and are put together with the scene's own arrays, so the bake equals the serial one
byte for byte.

Sharing the prepared scene: each worker process receives it once (pickled into the worker's initializer,
or scattered to every Dask worker once), never once per light. Worker processes are started by a fork
server, not forked from this process: numba's OpenMP threading layer, which the compiled kernels may have
started here, does not survive a fork.
"""

import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from . import compiled
from .bake import Progress, bake_light
from .bakefile import multiplicity_runs, pack_bits, runs_multiplicity, unpack_bits
from .errors import BadInput
from .lights import Light
from .memory import keep_freed_memory
from .prepared import PreparedScene
from .volumes import Volume

#: The per-light fields of a ``Volume`` sent as they are — with the silhouette and the bitsets, packed
#: below, everything but the scene's arrays it shares.
PLAIN_PARTS = ("light", "has_caps", "stats", "clamp_planes", "near_planes", "reach")

#: ``jobs=None`` uses worker processes only when the lights hold at least this much work (triangles ×
#: lights): below it a pool's start (~0.8 s: fork server, imports, the prepared scene, the kernel cache)
#: costs more than it saves — the bunny's two lights bake in 1.3 s serially, 2.9 s in two workers.
PARALLEL_MIN_WORK = 2_000_000


def volume_parts(volume: Volume) -> dict:
    """What crosses a process boundary for one light, packed as the file packs it (edges as u4,
    multiplicities as runs, bitsets as bits): a few hundred kilobytes for a 70k-triangle level."""
    return {**{name: getattr(volume, name) for name in PLAIN_PARTS},
            "side_edges": volume.side_edges.astype(np.uint32),
            "side_runs": multiplicity_runs(volume.side_multiplicity),
            "casting": pack_bits(volume.casting), "flipped": pack_bits(volume.flipped)}


def volume_from_parts(parts: dict, prepared: PreparedScene) -> Volume:
    scene = prepared.scene
    count = len(scene.faces)
    return Volume(vertices=scene.vertices, faces=scene.faces, vertex_objects=prepared.geometry.vertex_objects,
                  side_edges=parts["side_edges"].astype(np.int64),
                  side_multiplicity=runs_multiplicity(parts["side_runs"]),
                  casting=unpack_bits(parts["casting"], count), flipped=unpack_bits(parts["flipped"], count),
                  **{name: parts[name] for name in PLAIN_PARTS})


def bake_light_parts(prepared: PreparedScene, light, threads: int | None = None) -> dict:
    """``bake_light``, returning only the light's own parts (what crosses a process boundary). ``threads``:
    the compiled kernels' thread count for this call (a worker among several on one machine gets its share
    of the cores: more threads than cores make OpenMP's spinning threads slow every worker down)."""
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


_installed: dict = {}


def _install(prepared: PreparedScene, policy: str, threads: int) -> None:
    """Worker-process initializer: keep the prepared scene, follow the parent's kernel policy, and use
    ``threads`` numba threads (the cores divided among the workers, so they do not oversubscribe)."""
    compiled.policy = policy
    _installed.update(prepared=prepared, threads=threads)


def _bake_installed(index: int, light: Light) -> tuple[int, dict]:
    return index, bake_light_parts(_installed["prepared"], light, _installed["threads"])


def bake_lights(prepared: PreparedScene, lights: Sequence, jobs: int | None = None, scheduler: str | None = None,
                progress: Progress | None = None) -> list[Volume]:
    """Every light's volume, in order: serially for ``jobs=1`` (or one light), in ``jobs`` worker processes,
    or on the Dask cluster at ``scheduler`` (``tcp://HOST:PORT``). ``jobs=None``: every core when the
    lights hold enough work to pay for the pool (``PARALLEL_MIN_WORK``), else serially."""
    report = progress or (lambda stage, done, total: None)
    lights = [Light.parse(light) for light in lights]
    if scheduler is not None:
        parts = _on_dask(prepared, lights, scheduler, report)
    else:
        if jobs is None:
            worth_it = len(prepared.scene.faces) * len(lights) >= PARALLEL_MIN_WORK
            jobs = available_cores() if worth_it else 1
        if jobs < 1:
            raise BadInput(f"--jobs {jobs}: must be at least 1")
        jobs = min(jobs, len(lights))
        if jobs <= 1:
            parts = []
            for index, light in enumerate(lights):
                report("lights", index, len(lights))
                parts.append(bake_light_parts(prepared, light))
        else:
            parts = _in_processes(prepared, lights, jobs, report)
    report("lights", len(lights), len(lights))
    return [volume_from_parts(part, prepared) for part in parts]


def _in_processes(prepared, lights, jobs, report) -> list[dict]:
    context = multiprocessing.get_context("forkserver")
    # the fork server imports svkit (and numba, without running a kernel, so no OpenMP thread exists yet)
    # once; every worker forks from it with the modules loaded instead of importing them itself
    context.set_forkserver_preload(["svgeom.parallel", *(["svgeom.kernels"] if compiled.wanted(
        len(prepared.scene.faces)) else [])])
    threads = max(1, available_cores() // jobs)
    parts = [None] * len(lights)
    with ProcessPoolExecutor(jobs, mp_context=context, initializer=_install,
                             initargs=(prepared, compiled.policy, threads)) as pool:
        futures = [pool.submit(_bake_installed, index, light) for index, light in enumerate(lights)]
        for done, future in enumerate(as_completed(futures), 1):
            index, part = future.result()  # a light's BadInput or CertificateError surfaces here
            parts[index] = part
            report("lights", done, len(lights))
    return parts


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


def _on_dask(prepared, lights, scheduler, report) -> list[dict]:
    from distributed import as_completed as dask_completed  # noqa: PLC0415  (Dask loads only for --scheduler)

    client = dask_client(scheduler)
    try:
        shared = client.scatter(prepared, broadcast=True, hash=False)
        # one kernel thread per task: Dask workers run one task per thread (docs/BATCH.md: --nthreads 1)
        futures = {client.submit(bake_light_parts, shared, light, 1, pure=False): index
                   for index, light in enumerate(lights)}
        parts = [None] * len(lights)
        for done, future in enumerate(dask_completed(futures), 1):
            parts[futures[future]] = future.result()
            report("lights", done, len(lights))
        return parts
    finally:
        client.close()
