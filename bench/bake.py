"""Bake benchmark: edge-table time and per-light time on a >= 1M-triangle mesh, against smaller baselines.

The large mesh is made by subdividing a shipped mesh (spot.obj, 5,856 triangles) with trimesh until it has
at least 1M triangles. Run: ``.venv/bin/python bench/bake.py``. Prints a table and writes
``bench/results/bake.json``.
"""

import json
import platform
import time
import tracemalloc
from pathlib import Path

import numpy as np
import trimesh

import svgeom
from svgeom.intake import load_scene

ROOT = Path(__file__).resolve().parent.parent
LIGHTS = [(1.6, 2.4, 1.2, 1.0), (0.3, 1.0, 0.2, 0.0), (0.1, 0.2, 0.1, 1.0)]


def subdivided(path: Path, at_least: int):
    mesh = trimesh.load(str(path), force="mesh")
    mesh.merge_vertices()
    vertices, faces = mesh.vertices, mesh.faces
    while len(faces) < at_least:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return trimesh.Trimesh(vertices, faces, process=False)


def measure(name, mesh_or_path):
    started = time.perf_counter()
    scene = load_scene([mesh_or_path])
    intake = time.perf_counter() - started
    tracemalloc.start()
    result = svgeom.bake(scene, LIGHTS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    timings = result.statistics["timings"]
    per_light = [v.stats["time_volume_s"] + v.stats["time_certificate_s"] for v in result.volumes]
    return {
        "mesh": name,
        "triangles": int(len(scene.faces)),
        "intake_s": intake,
        "edge_table_s": timings["edge_table_s"],
        "components_s": timings["components_s"],
        "per_light_s": per_light,
        "per_light_mean_s": float(np.mean(per_light)),
        "silhouette_edges": [v.stats["silhouette_edges"] for v in result.volumes],
        "peak_python_memory_mb": peak / 2**20,
    }


def main():
    rows = [
        measure("spot.obj (baseline)", ROOT / "data/meshes/spot.obj"),
        measure("zdm2.obj", ROOT / "data/meshes/zdm2.obj"),
        measure("SheenCloth.glb", ROOT / "data/meshes/SheenCloth.glb"),
        measure("spot.obj subdivided", subdivided(ROOT / "data/meshes/spot.obj", 1_000_000)),
    ]
    header = f"{'mesh':24s} {'triangles':>10s} {'intake':>9s} {'edge table':>11s} {'components':>11s} " \
             f"{'per light':>10s} {'peak MB':>8s}"
    print(header)
    for r in rows:
        print(f"{r['mesh']:24s} {r['triangles']:10d} {r['intake_s']:8.3f}s {r['edge_table_s']:10.3f}s "
              f"{r['components_s']:10.3f}s {r['per_light_mean_s']:9.3f}s {r['peak_python_memory_mb']:8.0f}")
    out = ROOT / "bench/results/bake.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.processor() or platform.machine(), "cpus": 2,
                               "lights": LIGHTS, "rows": rows}, indent=2))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
