"""Parallel bakes: --jobs N equals the serial bake byte for byte, and so does a Dask cluster started with the
standard `dask scheduler` / `dask worker` commands; `svkit batch` bakes a manifest's scenes on a local or an
existing cluster, incrementally, reporting failing scenes, surviving a worker killed mid-batch."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import svgeom
from conftest import run_cli as run
from svgeom.bakefile import _encode
from svgeom.batch import read_manifest

DATA = Path(__file__).resolve().parents[1] / "data" / "meshes"
DASK = Path(sys.executable).with_name("dask")
LIGHTS = ["0.3,0.5,0.4,1", "0.2,1,0.1,0", "-0.3,0.5,0.2,1", "0,0.6,-0.3,1", "0.4,0.3,-0.2,1"]
ZDM2_LIGHTS = ["0.2,0.8,0.3,1", "0.6,0.9,0.5,1", "0.3,1,0.2,0", "0.1,0.7,0.9,1"]




def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two single-threaded workers (with their nanny), as a user starts them."""
    address = f"tcp://127.0.0.1:{free_port()}"
    env = {**os.environ, "DASK_LOGGING__DISTRIBUTED": "error"}
    scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                  "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    workers = subprocess.Popen([DASK, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    from distributed import Client

    try:
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for process in (workers, scheduler):
            process.terminate()
        for process in (workers, scheduler):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


def serial_bytes(scene, output) -> bytes:
    """The file a serial in-process bake of a manifest scene writes to ``output``."""
    bake = svgeom.bake(scene.scene.load(), scene.scene.lights, scene.scene.options)
    return b"".join(bytes(chunk) for chunk in _encode(bake, output))


def test_jobs_2_equals_jobs_1_byte_for_byte(tmp_path):
    args = ["bake", DATA / "bunny.ply", *[a for light in LIGHTS for a in ("--light", light)]]
    for jobs in (1, 2):
        result = run(*args, "--jobs", jobs, "-o", tmp_path / f"j{jobs}.svb")
        assert result.exit_code == 0, result.output
    assert (tmp_path / "j1.svb").read_bytes() == (tmp_path / "j2.svb").read_bytes()


def test_compiled_kernels_in_worker_processes_agree(tmp_path):
    """With the compiled kernels forced (as bench/perlight.py does), forked workers run their one-thread
    twins, and the bake still equals the serial one."""
    from svgeom import compiled, kernels

    old, compiled.policy = compiled.policy, "always"
    few, kernels._FEW_ITEMS = kernels._FEW_ITEMS, 0  # the serial bake's kernels threaded, even for 2 objects
    try:
        lights = [svgeom.Light.parse(light) for light in LIGHTS]
        serial = svgeom.bake([DATA / "spot.obj", DATA / "floor.ply"], lights, jobs=1)
        parallel = svgeom.bake([DATA / "spot.obj", DATA / "floor.ply"], lights, jobs=2)
    finally:
        compiled.policy, kernels._FEW_ITEMS = old, few
    assert b"".join(map(bytes, _encode(serial))) == b"".join(map(bytes, _encode(parallel)))


def test_a_dask_cluster_bakes_the_same_file(cluster, tmp_path):
    args = ["bake", DATA / "bunny.ply", *[a for light in LIGHTS for a in ("--light", light)]]
    assert run(*args, "--jobs", 1, "-o", tmp_path / "serial.svb").exit_code == 0
    result = run(*args, "--scheduler", cluster, "-o", tmp_path / "dask.svb")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "serial.svb").read_bytes() == (tmp_path / "dask.svb").read_bytes()


def test_a_scheduler_that_does_not_answer_is_one_line(tmp_path):
    nobody = f"tcp://127.0.0.1:{free_port()}"
    for args in (("bake", DATA / "bunny.ply", "--light", "0,1,0,0", "--scheduler", nobody, "-o", tmp_path / "x.svb"),
                 ("batch", write_manifest(tmp_path), "-o", tmp_path / "out", "--scheduler", nobody)):
        result = run(*args)
        assert result.exit_code == 2, result.output
        lines = [line for line in result.output.splitlines() if line.strip() and "scenes" not in line]
        assert len(lines) == 1 and "no Dask scheduler answers there" in lines[0], result.output
    assert not (tmp_path / "x.svb").exists() and not list((tmp_path / "out").glob("*.svb"))


def write_manifest(folder: Path, lights_per_scene: int = 2, broken: bool = False) -> Path:
    for name in ("spot.obj", "floor.ply", "bunny.ply"):
        if not (folder / name).exists():
            (folder / name).write_bytes((DATA / name).read_bytes())
    positions = [[1.6, 2.4, 1.2], [-1.2, 2.0, 0.8], [0.4, 3.0, -1.4], [1.0, 1.5, 1.0]]
    lights = "".join(f"[[scenes.lights]]\nkind = 'point'\nposition = {positions[i % 4]}\n"
                     for i in range(lights_per_scene))
    text = (f"[[scenes]]\nname = 'cow'\n[[scenes.meshes]]\npath = 'spot.obj'\n[[scenes.meshes]]\npath = 'floor.ply'\n"
            f"role = 'receiver'\n{lights}\n"
            f"[[scenes]]\nname = 'bunny'\n[[scenes.meshes]]\npath = 'bunny.ply'\n{lights}[scenes.bake]\ncull = false\n")
    if broken:
        (folder / "bad.obj").write_text("not a mesh\n")
        text += "\n[[scenes]]\nname = 'broken'\n[[scenes.meshes]]\npath = 'bad.obj'\n" + lights
    path = folder / "manifest.toml"
    path.write_text(text)
    return path


def test_batch_on_a_local_cluster_equals_serial_bakes_and_is_incremental(tmp_path):
    manifest = write_manifest(tmp_path)
    out = tmp_path / "out"
    result = run("batch", manifest, "-o", out, "--workers", 2, "--report", tmp_path / "report.json")
    assert result.exit_code == 0, result.output
    scenes = read_manifest(manifest)
    for scene in scenes:
        assert (out / f"{scene.name}.svb").read_bytes() == serial_bytes(scene, out / f"{scene.name}.svb"), scene.name
    report = json.loads((tmp_path / "report.json").read_text())
    tasks = [t for t in report["tasks"] if t["task"] != "scene"]
    assert {t["task"] for t in tasks} == {"prepare", "light 0", "light 1", "assemble"}
    assert all(t["worker"].startswith("tcp://") and t["seconds"] >= 0 and t["result"] == "ok" for t in tasks)
    again = run("batch", manifest, "-o", out)
    assert again.exit_code == 0 and "0 baked, 2 skipped" in again.output, again.output
    before = (out / "cow.svb").stat().st_mtime_ns
    with open(tmp_path / "bunny.ply", "ab") as handle:  # one mesh's content changes: only its scene rebakes
        handle.write(b"\n")
    changed = run("batch", manifest, "-o", out, "--workers", 1)
    assert changed.exit_code == 0 and "1 baked, 1 skipped" in changed.output, changed.output
    assert (out / "cow.svb").stat().st_mtime_ns == before
    forced = run("batch", manifest, "-o", out, "--workers", 1, "--force")
    assert "2 baked, 0 skipped" in forced.output


def test_a_failing_scene_is_reported_and_the_others_finish(tmp_path):
    manifest = write_manifest(tmp_path, broken=True)
    out = tmp_path / "out"
    result = run("batch", manifest, "-o", out, "--workers", 2)
    assert result.exit_code == 1, result.output
    assert "error:" in result.output and "bad.obj" in result.output and "Traceback" not in result.output
    assert "2 baked, 0 skipped, 1 failed" in result.output
    assert sorted(p.name for p in out.iterdir()) == [".svkit-batch.json", "bunny.svb", "cow.svb"]  # nothing partial


def test_bad_manifests_are_one_line(tmp_path):
    for text, message in (("[[scenes]]\nname = 'a/b'\n", "scenes[0].name"),
                          ("[[scenes]]\nname = 'x'\n[[scenes.meshes]]\npath = 'm.obj'\ncolour = 1\n",
                           "scenes[0].meshes[0].colour: unknown key"),
                          ("[[scenes]]\nname = 'x'\n[[scenes.meshes]]\npath = 'm.obj'\n", "has no lights"),
                          ("title = 1\n", "title: unknown key")):
        path = tmp_path / "m.toml"
        path.write_text(text)
        result = run("batch", path, "-o", tmp_path / "out")
        assert result.exit_code == 2 and message in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1


def test_a_worker_killed_mid_batch_is_survived(cluster, tmp_path):
    """kill -9 of the worker holding a prepared scene while its lights are baking: Dask recomputes what
    was lost on the other worker (the nanny restarts the killed one) and the batch still writes every file,
    equal to the serial bakes."""
    from distributed import Client

    manifest = write_manifest(tmp_path, lights_per_scene=40)
    out = tmp_path / "out"
    batch = subprocess.Popen([Path(sys.executable).with_name("svkit"), "batch", manifest, "-o", out, "--scheduler",
                              cluster], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    with Client(cluster, timeout="30s") as client:
        deadline = time.monotonic() + 60
        while killed is None and batch.poll() is None and time.monotonic() < deadline:
            holders = [w for w, keys in client.has_what().items() if any("prepare_task" in str(k) for k in keys)]
            if holders:
                pid = client.run(os.getpid, workers=[holders[0]])[holders[0]]
                os.kill(pid, signal.SIGKILL)
                killed = pid
            time.sleep(0.01)
    stdout, stderr = batch.communicate(timeout=300)
    assert killed is not None, "the batch finished before a prepared scene could be found to kill its worker"
    assert batch.returncode == 0, stdout + stderr
    for scene in read_manifest(manifest):
        assert (out / f"{scene.name}.svb").read_bytes() == serial_bytes(scene, out / f"{scene.name}.svb"), scene.name


def test_the_default_stays_serial_for_small_work(monkeypatch):
    """jobs=None bakes the first two lights itself and starts workers for the rest only when, at the
    second light's pace, they would take long enough to pay for them, and there are more than two cores
    — and the file stays the same."""
    from svgeom import parallel

    started = []
    in_processes = parallel._in_processes
    monkeypatch.setattr(parallel, "_in_processes", lambda *args: started.append(args) or in_processes(*args))
    monkeypatch.setattr(parallel, "available_cores", lambda: 4)  # the same on any machine
    prepared = svgeom.prepare([DATA / "bunny.ply"])
    serial = parallel.bake_lights(prepared, LIGHTS, jobs=1)
    assert not started
    parallel.bake_lights(prepared, LIGHTS, jobs=None)
    assert not started  # 16k triangles, 3 lights left at a few milliseconds each: serial
    monkeypatch.setattr(parallel, "PARALLEL_MIN_SECONDS", 0.0)
    measured = parallel.bake_lights(prepared, LIGHTS, jobs=None)
    assert len(started) == 1 and len(started[0][1]) == len(LIGHTS) - 2  # the first two baked here
    started.clear()
    monkeypatch.setattr(parallel, "available_cores", lambda: 2)
    parallel.bake_lights(prepared, LIGHTS, jobs=None)
    assert not started  # two cores: the serial bake's kernels use both already
    assert b"".join(map(bytes, _encode(svgeom.bake_of(prepared, serial)))) == \
        b"".join(map(bytes, _encode(svgeom.bake_of(prepared, measured))))


def test_a_small_scene_takes_the_kernels_when_its_culling_would_pay_for_them(monkeypatch):
    """A scene under ``compiled.MIN_TRIANGLES`` bakes with the numpy references unless it culls enough
    object pairs for its lights (``KERNEL_PAIR_LIGHTS``); then every light takes the kernels — in this
    process and in a Dask task's group alike —, and with culling off none does."""
    from svgeom import compiled, parallel

    used = []
    baked = parallel.bake_light_parts
    monkeypatch.setattr(parallel, "bake_light_parts",
                        lambda prepared, light: used.append(compiled.wanted(0)) or baked(prepared, light))
    meshes = [DATA / "bunny.ply", DATA / "floor.ply"]
    prepared = svgeom.prepare(meshes)
    assert not compiled.wanted(len(prepared.faces))
    parallel.bake_lights(prepared, LIGHTS, jobs=1)
    assert used == [False] * len(LIGHTS)  # 2 objects: 20 pairs × lights
    used.clear()
    monkeypatch.setattr(parallel, "KERNEL_PAIR_LIGHTS", 4 * len(LIGHTS))
    parallel.bake_lights(prepared, LIGHTS, jobs=1)
    assert used == [True] * len(LIGHTS)
    used.clear()
    monkeypatch.setattr(parallel, "bake_light_parts",
                        lambda prepared, light, threads: used.append(compiled.wanted(0)) or baked(prepared, light))
    parallel.bake_light_group(prepared, LIGHTS[:2], 1, len(LIGHTS))  # a Dask task: two of the bake's lights
    parallel.bake_light_group(prepared, LIGHTS[:2], 1)  # two lights alone: 4 pairs × 2, below the bound
    assert used == [True, True, False, False]
    used.clear()
    monkeypatch.setattr(parallel, "bake_light_parts",
                        lambda prepared, light: used.append(compiled.wanted(0)) or baked(prepared, light))
    parallel.bake_lights(svgeom.prepare(meshes, svgeom.BakeOptions(cull=False, clamp=False)), LIGHTS, jobs=1)
    assert used == [False] * len(LIGHTS)


def test_lights_are_grouped_into_tasks_in_order():
    """Up to eight tasks per worker thread, every light in exactly one, in order; few lights, or no worker
    joined yet: a task each."""
    from svgeom.parallel import light_groups

    for count, slots, tasks in ((64, 2, 16), (2, 2, 2), (100, 3, 20), (17, 1, 6), (40, 0, 40), (0, 4, 0)):
        groups = light_groups(count, slots)
        assert len(groups) == tasks, (count, slots)
        assert [i for group in groups for i in group] == list(range(count))


def test_a_killed_jobs_worker_is_one_line_not_a_hang(tmp_path):
    """A --jobs worker killed mid-bake (kill -9, the OOM killer) ends the command with one line and exit
    code 2, no file — not with a traceback, and not waiting forever for the other worker (which inherited
    the CLI's SIGTERM handler when it was forked, and ignored the pool's SIGTERM)."""
    code = "\n".join([
        "import os, signal, sys",
        "import svgeom.parallel as parallel",
        "from svcli.main import cli",
        "parallel.compiled.policy = 'never'  # the references: no kernel to compile in a fresh checkout",
        "baked = parallel._bake_inherited",
        "def dying(index, light):",  # light 0: always a worker's (this process bakes from the end)
        "    if index == 0:",
        "        os.kill(os.getpid(), signal.SIGKILL)",
        "    return baked(index, light)",
        "parallel._bake_inherited = dying",
        "cli(sys.argv[1:])"])
    output = tmp_path / "x.svb"
    lights = [a for light in ZDM2_LIGHTS * 3 for a in ("--light", light)]
    # zdm2: a light's parts (~350 kB) overfill a pipe, which is what left the other worker blocked
    result = subprocess.run([sys.executable, "-c", code, "bake", str(DATA / "zdm2.obj"), *lights, "--jobs", "2",
                             "-o", str(output)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "worker process died" in lines[0], result.stderr
    assert list(tmp_path.iterdir()) == []
