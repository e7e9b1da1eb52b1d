"""Benchmark (not a test): exact volumes vs shadow maps, wrong pixels against ray casting, three scenes.

Scenes: the demo (data/scenes/demo.toml: spot over a floor, light [1.6, 2.4, 1.2, 1]) and a game level
(data/meshes/zdm2.obj) twice: a point light inside one of its rooms, and a directional sun over the
whole level. For each: volumes (auto, stencil) and
shadow maps of 512², 1024², 2048² with 1×1, 3×3 and 5×5 PCF (default bias), compared with the ray-cast
reference by svrender.compare. Writes bench/results/compare.json, the demo's sheet to
docs/images/compare.png, and prints the Markdown tables for docs/TECHNIQUES.md.

    .venv/bin/python bench/compare.py [--size 640x360] [--repeats 3]
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

import svgeom
from svgeom.bakefile import write_atomic
from svrender import Camera
from svrender.compare import report_json, run_compare, sheet_png, table

ROOT = Path(__file__).resolve().parents[1]
SCENES = {
    "demo": {"meshes": ["data/meshes/spot.obj", "data/meshes/floor.ply"], "light": (1.6, 2.4, 1.2, 1),
             "eye": (1.2, 1.5, -3.2), "target": (-0.4, -0.4, -0.2), "up": (0, 1, 0), "fov": 40.0},
    "zdm2": {"meshes": ["data/meshes/zdm2.obj"], "light": (-103.6, 100.0, 0.0, 1),
             "eye": (-150.0, 100.0, -90.0), "target": (-80.0, 48.0, 40.0), "up": (0, 1, 0), "fov": 75.0},
    "zdm2-sun": {"meshes": ["data/meshes/zdm2.obj"], "light": (0.35, 1.0, 0.25, 0),
                 "eye": (200.0, 120.0, 150.0), "target": (0.0, 30.0, 0.0), "up": (0, 1, 0), "fov": 60.0},
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x360")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default="demo,zdm2,zdm2-sun")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    results = {"size": [width, height], "scenes": {}}
    for name in args.scenes.split(","):
        spec = SCENES[name]
        started = time.perf_counter()
        bake = svgeom.bake([str(ROOT / m) for m in spec["meshes"]], [spec["light"]])
        bake_s = time.perf_counter() - started
        camera = Camera(np.array(spec["eye"], float), np.array(spec["target"], float), np.array(spec["up"], float),
                        spec["fov"], width, height)
        report = run_compare(bake, camera, repeats=args.repeats)
        if name == "demo":
            write_atomic(ROOT / "docs" / "images" / "compare.png", sheet_png(report))
        results["scenes"][name] = {**report_json(report), "triangles": int(len(bake.faces)), "bake_s": bake_s,
                                   "meshes": spec["meshes"]}
        print(f"\n## {name} ({len(bake.faces):,} triangles, {width}x{height}, light {list(spec['light'])})\n")
        print(table(report))
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    write_atomic(ROOT / "bench" / "results" / "compare.json", json.dumps(results, indent=2, default=float).encode())


if __name__ == "__main__":
    main()
