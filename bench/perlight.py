"""Per-light benchmark: the prepared scene once, then ``bake_light`` per light, plain and default (cull +
clamp), against OGRE 14.6's per-frame stencil shadow cost on the same icospheres when OGRE is installed.

Scenes: icospheres 6/7/8 over an 8×8×0.1 floor with the ten moving point lights of
``../shared/peers/ogre_perlight.py``; spot.obj subdivided to 1.5 M triangles; zdm2.obj; generated levels of
200 and 2,000 objects (boxes, cards and shipped meshes on a ground) under point and directional lights.
Also: edge-table and weld throughput, the whole ``svkit bake`` of icosphere(8) + floor (wall time and peak
RSS of the process), and the kernels' cold start (compiling with an empty numba cache).

The per-light figures run the compiled kernels on every scene (``svgeom.compiled.policy = "always"``; a
one-shot bake of a scene under 50,000 triangles uses the numpy references instead). Run:
``.venv/bin/python bench/perlight.py`` (``--quick`` skips the largest scenes, ``--no-ogre`` the peer).
OGRE runs when ``SVKIT_OGRE_PYTHON`` (default ``../.venv-ogre/bin/python`` beside the checkout) has
``ogre-python`` and ``Xvfb`` is installed (``../shared/peers/README.md``): ``bench/ogre_frames.py`` times
its frames with and without stencil shadows, taking turns (the peers' mesh upload, ``ogre_render_mesh.py``,
builds its edge lists). Prints a table and writes ``bench/results/perlight.json``. Medians of each light's
time; this machine is shared and noisy.
"""

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from svgeom import compiled
from svgeom.bake import bake_light
from svgeom.edges import build_edge_table
from svgeom.intake import load_objects, load_scene, weld
from svgeom.lights import Light
from svgeom.options import BakeOptions
from svgeom.prepared import prepare

ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT / "data/meshes"
PEERS = Path(os.environ.get("SVKIT_PEERS", ROOT.parent / "shared/peers"))
OGRE_PYTHON = Path(os.environ.get("SVKIT_OGRE_PYTHON", ROOT.parent / ".venv-ogre/bin/python"))
PLAIN, DEFAULT = BakeOptions(cull=False, clamp=False), BakeOptions()


def moving_lights(count: int = 10) -> list[tuple]:
    """The point lights of ``ogre_perlight.py``: (2 + 0.5 (k mod 2) - 0.3 k, 1 + 0.3 k, 5 - 0.1 k)."""
    return [(2 + 0.5 * (k % 2) - 0.3 * k, 1 + 0.3 * k, 5 - 0.1 * k, 1.0) for k in range(count)]


def sphere_scene(subdivisions: int) -> list:
    """OGRE's scene: an icosphere at z = 1.5 over an 8×8×0.1 floor box."""
    sphere = trimesh.creation.icosphere(subdivisions)
    sphere.apply_translation([0, 0, 1.5])
    floor = trimesh.creation.box([8, 8, 0.1])
    floor.apply_translation([0, 0, -0.05])
    return [sphere, floor]


def subdivided_spot(at_least: int) -> list:
    mesh = trimesh.load(str(MESHES / "spot.obj"), force="mesh")
    mesh.merge_vertices()
    vertices, faces = mesh.vertices, mesh.faces
    while len(faces) < at_least:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return [trimesh.Trimesh(vertices, faces, process=False)]


def level_side(objects: int) -> float:
    """The side of a generated level's square ground: it grows with the square root of the object count,
    so the props' density stays the same."""
    return 4.0 * np.sqrt(objects)


def level(objects: int, seed: int = 0) -> list:
    """A generated level: a ground box and ``objects`` props on it — 60% boxes, 32% cards (one open quad,
    standing), 8% shipped meshes (spot, Spider, multibody), randomly placed, scaled and turned — on a
    ground whose side grows with the square root of the count (constant density)."""
    rng = np.random.default_rng(seed)
    side = level_side(objects)
    ground = trimesh.creation.box([side, side, 0.2])
    ground.apply_translation([0, 0, -0.1])
    shipped = [trimesh.load(str(MESHES / name), force="mesh") for name in ("spot.obj", "Spider_binary.stl",
                                                                          "multibody.stl")]
    for mesh in shipped:
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        mesh.apply_scale(1.5 / np.ptp(mesh.bounds, axis=0).max())
    props = []
    for _ in range(objects - 1):
        kind = rng.random()
        if kind < 0.6:
            mesh = trimesh.creation.box(rng.uniform(0.3, 1.5, 3))
        elif kind < 0.92:
            width, height = rng.uniform(0.5, 2.0, 2)
            corners = [[-width / 2, 0, 0], [width / 2, 0, 0], [width / 2, 0, height], [-width / 2, 0, height]]
            mesh = trimesh.Trimesh(corners,
                                   [[0, 1, 2], [0, 2, 3]], process=False)
        else:
            mesh = shipped[rng.integers(len(shipped))].copy()
        mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1]))
        mesh.apply_translation([*rng.uniform(-side / 2 + 1, side / 2 - 1, 2), -mesh.bounds[0, 2]])
        props.append(mesh)
    return [ground] + props


def level_lights(objects: int) -> list[tuple]:
    side = level_side(objects)
    return [(0.1 * side, 0.2 * side, 6.0, 1.0), (-0.3 * side, 0.1 * side, 8.0, 1.0), (0.3, 0.5, 1.0, 0.0),
            (-0.2, 0.4, 1.0, 0.0)]


#: The passes over the lights of the scenes measured together (one scene, or the two levels) go on past
#: ``--repeats`` until they have taken this long: a millisecond scene (the 200-object level, 12 lights in
#: 3 passes) would otherwise get its medians from a few dozen milliseconds of a noisy machine.
MIN_MEASURED_S = 2.0


def per_light(scenes: dict, repeats: int) -> dict:
    """Per (scene, configuration) of ``scenes`` — {(scene name, "plain" | "default"): (prepared, lights)}
    —: the median and all per-light times, and the last volume's reduction counts. Each pass goes over
    the scenes in turn and, within a scene, over its lights with its configurations taking turns light by
    light, so that the machine's slow spells — it is shared — fall on all alike and their ratios stay
    fair, while each scene keeps its own data in the caches for its lights, as a bake of its lights would:
    where several scenes take turns, each configuration bakes the scene's first light once untimed when
    the pass comes to it (else the first timed light would pay for the other scene's data in the caches).
    At least ``repeats`` passes, and more until ``MIN_MEASURED_S`` has gone by."""
    for prepared, lights in scenes.values():
        bake_light(prepared, lights[0])
    times = {key: [] for key in scenes}
    last = {}
    names = list(dict.fromkeys(name for name, _ in scenes))
    passes, started_all = 0, time.perf_counter()
    while passes < repeats or time.perf_counter() - started_all < MIN_MEASURED_S:
        passes += 1
        for name in names:
            keys = [key for key in scenes if key[0] == name]
            if len(names) > 1:
                for key in keys:
                    bake_light(scenes[key][0], scenes[key][1][0])
            for light in scenes[keys[0]][1]:
                for key in keys:
                    started = time.perf_counter()
                    last[key] = bake_light(scenes[key][0], light)
                    times[key].append(time.perf_counter() - started)
    return {key: {"median_s": float(np.median(values)), "min_s": float(np.min(values)), "passes": passes,
                  "times_s": values, "reduction": last[key].stats["reduction"],
                  "silhouette_edges": last[key].stats["silhouette_edges"]} for key, values in times.items()}


def measure(named_scenes, repeats) -> list[dict]:
    """A row per (name, meshes, lights) of ``named_scenes``, plain and default; several scenes measured
    together take turns, a pass over each in turn (``per_light``): the two generated levels, whose
    per-light times are compared with each other (growth) as well as plain with default. The lights are
    parsed once, as an engine keeps its lights: a tuple costs ~8 µs a bake to parse."""
    rows, scenes = [], {}
    for name, meshes, lights in named_scenes:
        row = {"scene": name}
        lights = [Light.parse(light) for light in lights]
        for label, options in (("plain", PLAIN), ("default", DEFAULT)):
            started = time.perf_counter()
            scenes[name, label] = prepare(meshes, options), lights
            row["prepare_s"] = time.perf_counter() - started
            row["prepare_timings"] = scenes[name, label][0].timings
        row["triangles"] = int(len(scenes[name, "plain"][0].faces))
        row["objects"] = int(len(scenes[name, "plain"][0].scene.object_names))
        rows.append(row)
    measured = per_light(scenes, repeats)
    for row in rows:
        name = row["scene"]
        row.update({label: measured[name, label] for label in ("plain", "default")})
        row["default_over_plain"] = row["default"]["median_s"] / row["plain"]["median_s"]
        row["plain_mtri_per_s"] = row["triangles"] / row["plain"]["median_s"] / 1e6
        print(f"{name:24s} {row['triangles']:9d} {row['objects']:6d} {1e3 * row['plain']['median_s']:9.1f} "
              f"{1e3 * row['default']['median_s']:9.1f} {row['default_over_plain']:6.2f}× "
              f"{row['plain_mtri_per_s']:7.1f}", flush=True)
    return rows


def throughput(repeats: int) -> dict:
    """Edge table, the weld alone, and the whole intake less parsing (hash, weld, clean, duplicate count) on
    icosphere(8), indexed and as a triangle soup; parsing of its PLY file apart."""
    sphere = trimesh.creation.icosphere(8)
    faces = np.asarray(sphere.faces, np.int64)
    soup = trimesh.Trimesh(sphere.vertices[sphere.faces].reshape(-1, 3), np.arange(3 * len(faces)).reshape(-1, 3),
                           process=False)
    result = {"triangles": int(len(faces))}

    def timed(function):
        function()
        samples = []
        for _ in range(repeats):
            started = time.perf_counter()
            function()
            samples.append(time.perf_counter() - started)
        return float(np.median(samples))

    result["edge_table_s"] = timed(lambda: build_edge_table(faces))
    tolerance = 1e-6 * float(np.linalg.norm(np.ptp(sphere.vertices, axis=0)))
    result["weld_s"] = timed(lambda: weld(np.asarray(sphere.vertices), faces, tolerance))
    result["intake_indexed_s"] = timed(lambda: load_scene([sphere]))
    result["intake_soup_s"] = timed(lambda: load_scene([soup]))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "sphere.ply"
        sphere.export(path)
        result["parse_ply_s"] = timed(lambda: load_objects(path))
    for key in ("edge_table", "weld", "intake_indexed", "intake_soup"):
        result[f"{key}_mtri_per_s"] = len(faces) / result[f"{key}_s"] / 1e6
    print(f"edge table {1e3 * result['edge_table_s']:.0f} ms ({result['edge_table_mtri_per_s']:.1f} M tri/s); "
          f"weld {1e3 * result['weld_s']:.0f} ms ({result['weld_mtri_per_s']:.1f} M tri/s); whole intake "
          f"(hash, weld, clean, duplicates) indexed {1e3 * result['intake_indexed_s']:.0f} ms "
          f"({result['intake_indexed_mtri_per_s']:.1f} M tri/s), soup {1e3 * result['intake_soup_s']:.0f} ms "
          f"({result['intake_soup_mtri_per_s']:.1f} M tri/s); PLY parse {1e3 * result['parse_ply_s']:.0f} ms",
          flush=True)
    return result


def cli_bake(repeats: int) -> dict:
    """The whole ``svkit bake`` of icosphere(8) + floor, one light, plain and default: wall time and the
    child's peak RSS (``ru_maxrss``), in bytes per triangle. Each run is its own process."""
    svkit = shutil.which("svkit", path=str(Path(sys.executable).parent)) or "svkit"
    result = {}
    with tempfile.TemporaryDirectory() as folder:
        paths = []
        for index, mesh in enumerate(sphere_scene(8)):
            paths.append(str(Path(folder) / f"part{index}.ply"))
            mesh.export(paths[-1])
        triangles = sum(len(mesh.faces) for mesh in sphere_scene(8))
        for label, flags in (("plain", ["--no-cull", "--no-clamp"]), ("default", [])):
            walls, peaks = [], []
            for _ in range(repeats):
                command = [svkit, "bake", *paths, "--light", "2,1,5,1", "-o", str(Path(folder) / "out.svb"), *flags]
                code = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
                        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); "
                        "print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
                out = subprocess.run([sys.executable, "-c", code, *command], check=True, capture_output=True,
                                     text=True).stdout.split()
                walls.append(float(out[0]))
                peaks.append(int(out[1]) * 1024)
            result[label] = {"wall_s": float(np.median(walls)), "peak_rss_bytes": int(np.median(peaks)),
                             "bytes_per_triangle": float(np.median(peaks)) / triangles}
            print(f"svkit bake icosphere(8)+floor, {label}: {result[label]['wall_s']:.2f} s wall, "
                  f"{result[label]['peak_rss_bytes'] / 2**20:.0f} MiB peak RSS "
                  f"({result[label]['bytes_per_triangle']:.0f} B/triangle)", flush=True)
        result["triangles"] = triangles
    return result


def cold_start() -> dict:
    """Seconds to compile the kernels (an empty numba cache) versus loading them from the cache: the first
    bake of a small mesh in a fresh process, twice with one new cache folder."""
    code = ("import time; t = time.perf_counter(); import svgeom; svgeom.compiled.policy = 'always'; "
            "svgeom.bake([sys.argv[1]], [(0.3, 0.5, 2.0, 1.0)]); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        environment = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [float(subprocess.run([sys.executable, "-c", "import sys; " + code, str(MESHES / "spot.obj")],
                                     check=True, capture_output=True, text=True, env=environment).stdout)
                for _ in range(2)]
    result = {"compile_s": runs[0], "cached_s": runs[1]}
    print(f"cold start: first bake {runs[0]:.1f} s with an empty kernel cache, {runs[1]:.1f} s cached", flush=True)
    return result


def ogre(subdivisions) -> dict:
    """OGRE's per-frame shadow cost per icosphere, {triangles: the ``bench/ogre_frames.py`` row}: its
    techniques taking turns frame block by frame block under a private Xvfb, the median of the rounds'
    stencil-minus-plain differences (a single difference of two frame times, ``ogre_perlight.py``'s, swung
    from -1 to 36 ms on icosphere(8))."""
    driver = ROOT / "bench/ogre_frames.py"
    if not (OGRE_PYTHON.exists() and (PEERS / "ogre_render_mesh.py").exists() and shutil.which("Xvfb")):
        print(f"OGRE not run: needs {OGRE_PYTHON} with ogre-python, {PEERS} and Xvfb", flush=True)
        return {}
    display = ":97"
    server = subprocess.Popen(["Xvfb", display, "-screen", "0", "1024x768x24"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        time.sleep(2)
        output = subprocess.run([str(OGRE_PYTHON), str(driver), str(PEERS), *map(str, subdivisions)],
                                capture_output=True, text=True, env={**os.environ, "DISPLAY": display},
                                timeout=900).stdout
    finally:
        server.terminate()
        server.wait()
    rows = [json.loads(line) for line in output.splitlines() if line.startswith("{")]
    for row in rows:
        low, _, high = row["round_quartiles_ms"]
        print(f"OGRE, {row['triangles']} caster tris: shadow cost {row['shadow_cost_ms']:.1f} ms a frame (median of "
              f"{row['rounds']} rounds, quartiles {low:.1f}-{high:.1f}; frames {row['plain_ms']:.1f} ms plain, "
              f"{row['stencil_ms']:.1f} ms stencil)", flush=True)
    return {row["triangles"]: row for row in rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="skip icosphere(8), the 1.5 M spot and 2,000 objects")
    parser.add_argument("--no-ogre", action="store_true")
    parser.add_argument("--repeats", type=int, default=3, help="passes over each scene's lights")
    args = parser.parse_args()
    compiled.policy = "always"  # per-light speed for many lights: the kernels even on the 200-object level
    spheres = [6, 7] if args.quick else [6, 7, 8]
    results = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
               "python": platform.python_version(), "command": " ".join(["bench/perlight.py", *sys.argv[1:]])}
    results["cold_start"] = cold_start()
    print(f"{'scene':24s} {'triangles':>9s} {'objs':>6s} {'plain ms':>9s} {'default':>9s} {'ratio':>7s} "
          f"{'M tri/s':>7s}")
    rows = [row for k in spheres for row in measure([(f"icosphere({k}) + floor", sphere_scene(k), moving_lights())],
                                                    args.repeats)]
    if not args.quick:
        rows += measure([("spot subdivided", subdivided_spot(1_400_000), moving_lights())], args.repeats)
    rows += measure([("zdm2.obj", [str(MESHES / "zdm2.obj")], [(0.6, 1.2, 0.9, 1.0), (0.3, 1.0, 0.2, 0.0)])],
                    args.repeats)
    # the two levels together, taking turns: their growth is a ratio of two scenes' times
    rows += measure([(f"level {count} objects", level(count), level_lights(count))
                     for count in ([200] if args.quick else [200, 2000])], args.repeats)
    results["rows"] = rows
    results["throughput"] = throughput(args.repeats)
    if not args.quick:
        results["cli_bake"] = cli_bake(2)
    if not args.no_ogre:
        peer = ogre(spheres)
        results["ogre"] = {str(tris): row for tris, row in peer.items()}
        costs = {tris: row["shadow_cost_ms"] / 1e3 for tris, row in peer.items()}
        for row in rows:
            sphere = re.match(r"icosphere\((\d)\)", row["scene"])
            if sphere:
                tris = 20 * 4 ** int(sphere.group(1))
                if tris in costs:
                    row["ogre_s"] = costs[tris]
                    if costs[tris] <= 0:  # a difference of two frame times below their noise: no ratio
                        print(f"{row['scene']}: OGRE's shadow cost {1e3 * costs[tris]:.1f} ms is below the noise of "
                              "its frame times; no ratio", flush=True)
                        continue
                    row["plain_over_ogre"] = row["plain"]["median_s"] / costs[tris]
                    print(f"{row['scene']}: svkit plain per light {1e3 * row['plain']['median_s']:.1f} ms, "
                          f"OGRE {1e3 * costs[tris]:.1f} ms per frame: svkit takes {row['plain_over_ogre']:.2f}× "
                          f"OGRE's time ({1 / row['plain_over_ogre']:.2f}× its throughput)", flush=True)
    levels = [r for r in rows if r["scene"].startswith("level")]
    if len(levels) == 2:
        results["level_growth_default"] = levels[1]["default"]["median_s"] / levels[0]["default"]["median_s"]
        print(f"level 200 -> 2,000 objects: default per light grows {results['level_growth_default']:.1f}×")
    out = ROOT / "bench/results/perlight.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
