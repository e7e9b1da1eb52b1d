"""``svkit batch``: many scenes, each prepared once and its lights baked as tasks on a Dask cluster
(docs/BATCH.md).

The manifest (TOML) lists ``[[scenes]]``, each with a ``name`` (the output is ``OUTDIR/NAME.svb``) and
either ``scene = "file.toml"`` (a scene file) or the scene-file keys inline (``[[scenes.meshes]]``,
``[[scenes.lights]]``, ``[scenes.bake]``; paths relative to the manifest).

Per scene the task graph is: ``prepare`` (reads the meshes — the workers must see the same paths: a shared
file system, or one machine) → light tasks on the prepared scene, a few lights each
(``parallel.light_groups``: up to eight tasks per worker thread) → ``assemble``, which
encodes the ``.svb`` on a worker; the driver writes it atomically into OUTDIR. A worker that dies loses
its tasks and what it held, and Dask recomputes them elsewhere (the prepared scene is a task result, not
scattered data, so it can be recomputed). A scene whose task raises (bad mesh, certificate failure) is
reported with its one-line error; the others go on.

Incremental: each scene's key is the SHA-256 of the svkit version, its manifest entry, the content of every
input file (meshes, scene file) and its options; ``OUTDIR/.svkit-batch.json`` records the key of every
output written. An output whose key is unchanged (and whose file exists) is skipped.
"""

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .bake import bake_of
from .bakefile import _encode, write_atomic
from .errors import BadInput, SvkitError
from .intake import sha256_of
from .parallel import bake_light_group, light_groups, task_slots, volume_from_parts
from .prepared import prepare
from .scene import Scene, read_scene, scene_from_table

STATE_FILE = ".svkit-batch.json"


@dataclass
class BatchScene:
    name: str
    scene: Scene
    entry: dict  # the manifest entry as written (part of the key)
    inputs: list[str] = field(default_factory=list)  # files whose content is part of the key

    @property
    def key(self) -> str:
        digest = hashlib.sha256()
        record = {"svkit": __version__, "entry": self.entry, "options": self.scene.options.as_dict(),
                  "inputs": [[path, sha256_of(Path(path))] for path in self.inputs]}
        digest.update(json.dumps(record, sort_keys=True, default=str).encode())
        return digest.hexdigest()


def read_manifest(path) -> list[BatchScene]:
    """The manifest's scenes, validated (one line naming the file and the key on any problem)."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{path}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as error:
        raise BadInput(f"{path}: cannot read manifest ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise BadInput(f"{path}: not valid TOML ({error})") from None
    unknown = sorted(set(document) - {"scenes"})
    if unknown:
        raise BadInput(f"{path}: {unknown[0]}: unknown key")
    entries = document.get("scenes")
    if not isinstance(entries, list) or not entries:
        raise BadInput(f"{path}: scenes: the manifest needs at least one [[scenes]] entry")
    scenes, names = [], set()
    for index, entry in enumerate(entries):
        where = f"scenes[{index}]"
        if not isinstance(entry, dict):
            raise BadInput(f"{path}: {where}: expected a table")
        name = entry.get("name")
        if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
            raise BadInput(f"{path}: {where}.name: expected a file name (no '/', not starting with '.'), "
                           f"got {name!r}")
        if name in names:
            raise BadInput(f"{path}: {where}.name: {name!r} is used twice")
        names.add(name)
        if "scene" in entry:
            extra = sorted(set(entry) - {"name", "scene"})
            if extra:
                raise BadInput(f"{path}: {where}.{extra[0]}: a scene = ... entry takes only name and scene")
            if not isinstance(entry["scene"], str):
                raise BadInput(f"{path}: {where}.scene: expected a path")
            scene_path = (path.parent / entry["scene"]).resolve()
            scene = read_scene(scene_path)
            inputs = [str(scene_path)]
        else:
            scene = scene_from_table(path, entry, where, own_keys=("name",))
            inputs = []
        if not scene.lights:
            raise BadInput(f"{path}: {where}: the scene has no lights")
        scenes.append(BatchScene(name, scene, entry, inputs + [mesh.path for mesh in scene.meshes]))
    return scenes


def _where() -> str:
    try:
        from distributed import get_worker  # noqa: PLC0415  (only ever called inside a Dask task)

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


def _task(work, *inputs):
    """Run ``work(*values)`` on the values of upstream ``(value, info)`` results, as ``(result, info)``:
    info says where it ran and how long it took; an svkit error (bad input, certificate failure) — its own
    or an upstream one — is the result's ``error`` instead of an exception, so an expected failure is one
    line in the report rather than a worker traceback."""
    started = time.perf_counter()
    info = {"worker": _where()}
    failed = next((upstream["error"] for _, upstream in inputs if "error" in upstream), None)
    result = None
    if failed is not None:
        info["error"] = failed
    else:
        try:
            result = work(*(value for value, _ in inputs))
        except SvkitError as error:
            info["error"] = str(error).splitlines()[0]
    info["seconds"] = time.perf_counter() - started
    return result, info


def prepare_task(scene: Scene):
    return _task(lambda: prepare(scene.load(), scene.options))


def lights_task(prepared, lights, bake_lights: int):
    """Some of the ``bake_lights`` lights of one scene (``parallel.bake_light_group``)."""
    return _task(lambda value: bake_light_group(value, lights, 1, bake_lights), prepared)


def _assemble(output, prepared, *groups):
    bake = bake_of(prepared, [volume_from_parts(parts, prepared) for group in groups for parts in group])
    return b"".join(bytes(chunk) for chunk in _encode(bake, output))


def group_name(group: range) -> str:
    """A light task's name in the report: ``light 3``, or ``lights 4-7`` for a group."""
    return f"light {group[0]}" if len(group) == 1 else f"lights {group[0]}-{group[-1]}"


def assemble_task(output, groups, prepared, *lights):
    """The encoded ``.svb`` of the file ``output``, with the infos of the tasks it was made from (so the
    driver never fetches the prepared scene itself); ``lights``: the results of the light tasks of
    ``groups``."""
    result, info = _task(lambda *values: _assemble(output, *values), prepared, *lights)
    info["upstream"] = [("prepare", prepared[1])] + [(group_name(group), light[1])
                                                      for group, light in zip(groups, lights)]
    return result, info


def _state(outdir: Path) -> dict:
    try:
        state = json.loads((outdir / STATE_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return state if isinstance(state, dict) else {}


def stale_scenes(scenes: list[BatchScene], outdir, force: bool = False) -> dict[str, str]:
    """{name: key} of the scenes to bake: all with ``force``, else those whose key differs from the one
    recorded for their output, or whose output is missing."""
    outdir = Path(outdir)
    state = _state(outdir)
    keys = {item.name: item.key for item in scenes}
    return {name: key for name, key in keys.items()
            if force or state.get(name) != key or not (outdir / f"{name}.svb").is_file()}


def run_batch(scenes: list[BatchScene], outdir, client, stale: dict[str, str], on_result=None) -> list[dict]:
    """Bake the ``stale`` scenes (``stale_scenes``) on ``client``'s cluster (None: there are none); returns
    one record per task: scene, task, worker, seconds, result ("ok", "baked", "skipped" or the error)."""
    outdir = Path(outdir)
    state = _state(outdir)
    records, pending = [], []
    slots = task_slots(client) if stale else 0
    for item in scenes:
        key = stale.get(item.name)
        if key is None:
            records.append({"scene": item.name, "task": "scene", "worker": None, "seconds": 0.0,
                            "result": "skipped", "lights": len(item.scene.lights)})
            if on_result:
                on_result(records[-1])
            continue
        prepared = client.submit(prepare_task, item.scene, pure=False)
        groups = light_groups(len(item.scene.lights), slots)
        lights = [client.submit(lights_task, prepared, [item.scene.lights[i] for i in group],
                                len(item.scene.lights), pure=False) for group in groups]
        assembled = client.submit(assemble_task, str(outdir / f"{item.name}.svb"), groups, prepared, *lights,
                                  pure=False)
        pending.append((item, key, assembled))
    for item, key, assembled in pending:
        started = time.perf_counter()
        data, info = assembled.result()
        if data is None:  # a bad mesh, a certificate failure: this scene fails, the others go on
            records.append({"scene": item.name, "task": "scene", "worker": None, "seconds": 0.0,
                            "result": f"error: {info['error']}", "lights": len(item.scene.lights)})
            if on_result:
                on_result(records[-1])
            continue
        write_atomic(outdir / f"{item.name}.svb", data)
        state[item.name] = key
        write_atomic(outdir / STATE_FILE, json.dumps(state, indent=1, sort_keys=True).encode())
        for task, task_info in info["upstream"] + [("assemble", info)]:
            records.append({"scene": item.name, "task": task, "worker": task_info["worker"],
                            "seconds": task_info["seconds"], "result": "ok"})
        records.append({"scene": item.name, "task": "scene", "worker": None,
                        "seconds": time.perf_counter() - started, "result": "baked",
                        "lights": len(item.scene.lights), "bytes": len(data)})
        if on_result:
            on_result(records[-1])
    return records


def local_cluster(workers: int):
    """A ``distributed.LocalCluster`` of ``workers`` single-threaded worker processes, quiet."""
    import dask  # noqa: PLC0415  (Dask loads only for a batch)
    from distributed import LocalCluster  # noqa: PLC0415  (the same)

    dask.config.set({"logging.distributed": "critical", "distributed.worker.daemon": False})
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
