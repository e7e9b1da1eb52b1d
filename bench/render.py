"""Render benchmark (not a test): frame time per method and backend at 1280×720, 10k–1M triangles.

Scenes: the Stanford bunny (16k triangles, open, some valence-4 edges) subdivided 0–3 times (midpoint, ×4
each: 16k, 65k, 261k, 1.04M triangles) over a floor quad, one point light. For every scene, method and
backend: one frame with the fill measurement (fill figures), then ``--repeats`` frames without it (the
per-light method choice — one CPU winding-number query and the near-ball test — is cached per camera after the
first frame and reported separately), timed by wall clock around glFinish (llvmpipe's time-elapsed queries
measure submission, not rasterisation, so the GPU-query figure is recorded but not trusted on llvmpipe);
the depth + ambient and lit passes of those frames too. ``--lit-drawn``: on the snapped pipeline, the lit
pass draws the scene again with depth test ``==`` instead of its deferred pass over the screen (for
comparison; both shade the same pixels, ``tests/test_depth.py``). ``--baked-caps``: draw the bake's own caps,
one dark and one light cap per casting triangle, instead of the fans over the silhouette that may stand
for them (``svrender.drawlist``; the same counts, ``tests/test_cap_fans.py``).
Writes bench/results/render.json (or --output) and prints a table.

    .venv/bin/python bench/render.py [--size 1280x720] [--levels 0 1 2 3] [--repeats 3] [--depth rasterised]
                                     [--lit-drawn] [--baked-caps]
"""

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "src"), str(ROOT / "cli")]

import svgeom
from svrender import Camera, drawlist
from svrender.context import gl_info
from svrender.renderer import Renderer

METHODS = ("zpass", "zfail", "zpass-offset", "auto")
BACKENDS = ("stencil", "counter")
LIGHT = (0.12, 0.35, 0.10, 1.0)


def build_scene(folder: Path, level: int) -> list[str]:
    mesh = trimesh.load(ROOT / "data" / "meshes" / "bunny.ply", force="mesh")
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    for _ in range(level):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    path = folder / f"bunny_{level}.ply"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    y = float(vertices[:, 1].min())
    floor = np.array([[-0.4, y, -0.4], [0.4, y, -0.4], [0.4, y, 0.4], [-0.4, y, 0.4]])
    trimesh.Trimesh(floor, [[0, 2, 1], [0, 3, 2]], process=False).export(folder / "floor.ply")
    return [str(path), str(folder / "floor.ply")]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--depth", choices=["auto", "snapped", "rasterised"], default="auto",
                        help="the renderer's depth mode (auto: snapped on llvmpipe)")
    parser.add_argument("--lit-drawn", action="store_true",
                        help="snapped pipeline: the lit pass draws the scene again (depth ==), not deferred")
    parser.add_argument("--baked-caps", action="store_true",
                        help="draw the bake's own caps, not the fans over the silhouette")
    parser.add_argument("--output", default=str(ROOT / "bench" / "results" / "render.json"))
    args = parser.parse_args(argv)
    drawlist.FAN_CAPS = not args.baked_caps
    width, height = (int(v) for v in args.size.split("x"))
    camera = Camera((0.22, 0.26, 0.30), (-0.03, 0.08, -0.02), (0, 1, 0), 40, width, height)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for level in args.levels:
            paths = build_scene(Path(tmp), level)
            started = time.perf_counter()
            bake = svgeom.bake(paths, [LIGHT])
            bake_s = time.perf_counter() - started
            triangles = len(bake.faces)
            volume_triangles = int(len(bake.volumes[0].indices))  # the bake's, not what the fans make of it
            with Renderer(bake, args.depth) as renderer:
                if args.lit_drawn:  # (programs are shared per context: for this process, which only benchmarks)
                    renderer.volume_programs.lit_deferred = None
                renderer.render(camera, "zfail", "stencil", measure=False)  # warm-up: upload, compile
                for method in METHODS:
                    for backend in BACKENDS:
                        measured = renderer.render(camera, method, backend, measure=True, wrap_check=False)
                        count = measured.stats.passes_named("count")[0]
                        fill = measured.stats.passes_named("fill")[0]
                        results = [renderer.render(camera, method, backend, measure=False).stats
                                   for _ in range(args.repeats)]
                        frames = [r.frame for r in results]
                        wall = [f.wall_ms for f in frames]

                        def pass_ms(name, results=results):
                            return float(np.median([sum(p.wall_ms for p in r.passes_named(name)) for r in results]))

                        row = {
                            "triangles": triangles, "volume_triangles": volume_triangles, "method": method,
                            "chosen": measured.stats.lights[0].method, "backend": backend,
                            "frame_ms_median": float(np.median(wall)), "frame_ms_min": float(np.min(wall)),
                            "count_ms": count.wall_ms, "depth_ms": pass_ms("depth+ambient"), "lit_ms": pass_ms("lit"),
                            "choose_ms": measured.stats.frame.cpu_ms,
                            "gpu_query_ms": float(np.median([f.gpu_ms for f in frames])),
                            "draw_calls": frames[0].draw_calls,
                            "volume_fragments": count.fill.volume_fragments,
                            "volume_fragments_unweighted": fill.figures["volume_fragments_unweighted"],
                            "count_updates": count.fill.count_updates,
                            "max_depth_complexity": fill.figures["max_depth_complexity"],
                            "shadowed_pixels": measured.stats.shadowed_light0,
                            "bake_s": bake_s,
                        }
                        rows.append(row)
                        print(f"{triangles:>9} {method:>12} ({row['chosen']:>12}) {backend:>8} "
                              f"frame {row['frame_ms_median']:8.1f} ms  depth {row['depth_ms']:7.1f} ms  "
                              f"count {row['count_ms']:8.1f} ms  lit {row['lit_ms']:7.1f} ms  "
                              f"choose {row['choose_ms']:7.1f} ms  fill {row['volume_fragments']:>11} "
                              f"updates {row['count_updates']:>11}  draws {row['draw_calls']}", flush=True)
    result = {"size": [width, height], "gl": gl_info(), "machine": platform.platform(),
              "processor": platform.processor(), "repeats": args.repeats, "depth": args.depth,
              "lit": "drawn" if args.lit_drawn else "auto",
              "caps": "baked" if args.baked_caps else "fans", "rows": rows}
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=2))
    print(f"\n{gl_info()['GL_RENDERER']}, {width}x{height}; wrote {args.output}")
    print(markdown_table(rows))


def markdown_table(rows) -> str:
    lines = ["| triangles | method (chosen) | backend | frame ms | depth pass ms | count pass ms | lit pass ms | "
             "method choice ms | volume fragments | count updates | draw calls |",
             "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        chosen = r["method"] if r["method"] == r["chosen"] else f"{r['method']} ({r['chosen']})"
        lines.append(f"| {r['triangles']:,} | {chosen} | {r['backend']} | {r['frame_ms_median']:.1f} | "
                     f"{r['depth_ms']:.1f} | {r['count_ms']:.1f} | {r['lit_ms']:.1f} | "
                     f"{r['choose_ms']:.1f} | {r['volume_fragments']:,} | "
                     f"{r['count_updates']:,} | {r['draw_calls']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
