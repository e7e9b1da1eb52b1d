"""Depth that agrees with coverage: wrong pixels and negative counts, rasterised vs snapped depth.

llvmpipe snaps coverage to 1/256 px but takes depth from the unsnapped positions, which tears the ±m of
nearly edge-on volume sides apart (``../shared/research/sparkles-llvmpipe.md``); the renderer's snapped
pipeline (``Renderer(bake, depth="snapped")``, the default there) writes the depth of the very triangle that
decides coverage. This benchmark renders the same views both ways, for every counting method and both
backends, and reports per scene:

* pixels outside the 1-px shadow-boundary band where the mask disagrees with ray casting;
* pixels with a negative count (counter backend: the count itself; stencil: a count of 128..255, i.e. a
  negative one modulo 256) — impossible for a valid method on exact depth;
* the count pass's wall time (glFinish-bracketed, with the snapped pipeline's view culling on the CPU),
  median over the views — both depth modes taking turns frame by frame, a single view timed ``FRAMES``
  times, and every view again while either mode's passes add up to under ``TIMED_MS``.

Scenes: ``bench/fill.py``'s crowd (100 cows on a ground, a low sun; the plain bake, as in the research's
reproduction) over its 20 orbit views, and ``bench/compare.py``'s three views (demo, zdm2 point light,
zdm2 sun; default bakes).

    .venv/bin/python bench/depth.py [--size 480x270] [--views 20] [--baked-caps]

``--baked-caps``: both modes draw the bake's own caps instead of the fans over the silhouette that may
stand for them (``svrender.drawlist``).

Prints a table and writes ``bench/results/depth.json``.
"""

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import compare
import fill
import svgeom
from svrender import Camera, drawlist
from svrender.context import gl_info
from svrender.renderer import Renderer
from svrender.verify import LIT, SHADOWED, ground_truth, negative_counts

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("auto", "zfail", "zpass-offset")
BACKENDS = ("stencil", "counter")
DEPTHS = ("rasterised", "snapped")


def count_pass_ms(result) -> float:
    """The count passes' wall time, with the snapped pipeline's choice of the volume triangles in view
    (``view_cull_ms``, on the CPU before the pass) counted in."""
    return sum(p.wall_ms + p.figures.get("view_cull_ms", 0.0) for p in result.stats.passes_named("count"))


def relative_rows(times: dict, base: str) -> dict:
    """{name: {"count_pass_ms_median", "over_rasterised", "times_ms"}} from {name: count-pass times in
    ms}, each median over ``base``'s, printed a line a name: the tables of ``bench/snapcost.py`` and
    ``bench/computecost.py``."""
    reference = statistics.median(times[base])
    width = max(map(len, times)) + 2
    rows = {}
    for name, values in times.items():
        median = statistics.median(values)
        rows[name] = {"count_pass_ms_median": median, "over_rasterised": median / reference, "times_ms": values}
        print(f"{name:{width}s}{median:8.1f} ms{median / reference:7.2f}x")
    return rows


#: Frames timed per view and setting: a scene of one view is timed this many times, the crowd's 20 once each.
FRAMES = 10
#: ... and at least this much count-pass time per depth mode and setting, more frames taken where the passes
#: are short: the medians of 9 demo frames (2-5 ms passes, glFinish-bracketed) moved by 1.3x from run to run.
TIMED_MS = 400.0


def measure(name: str, bake, cameras) -> dict:
    """Both depth modes side by side (two renderers on one context, taking turns frame by frame, so the
    machine's slow spells fall on both alike): per method and backend, the wrong and negative pixels of
    each view and the count pass's time over ``FRAMES`` frames in all (more where they take under
    ``TIMED_MS``)."""
    truths = [ground_truth(bake, camera) for camera in cameras]
    repeats = max(1, FRAMES // len(cameras))
    rows = {}
    renderers = {depth: Renderer(bake, depth) for depth in DEPTHS}
    try:
        for method in METHODS:
            for backend in BACKENDS:
                found = {depth: {"wrong": 0, "negative": 0, "times": [], "per_view": []} for depth in DEPTHS}
                for renderer in renderers.values():
                    renderer.render(cameras[0], method, backend, measure=False)  # warm: programs, buffers
                for index, (camera, truth) in enumerate(zip(cameras, truths)):
                    receivers = (truth.classes == LIT) | (truth.classes == SHADOWED)
                    expected = (truth.classes == SHADOWED).astype(np.uint8)
                    for repeat in range(repeats):
                        for depth, renderer in renderers.items():
                            result = renderer.render(camera, method, backend, measure=False)
                            found[depth]["times"].append(count_pass_ms(result))
                            if repeat:
                                continue
                            view_wrong = int((receivers & ~truth.band & (result.mask != expected)).sum())
                            view_negative = int(negative_counts(result, backend).sum())
                            found[depth]["wrong"] += view_wrong
                            found[depth]["negative"] += view_negative
                            if view_wrong or view_negative:
                                found[depth]["per_view"].append({"view": index, "wrong": view_wrong,
                                                                 "negative": view_negative})
                while min(sum(row["times"]) for row in found.values()) < TIMED_MS:
                    for camera in cameras:
                        for depth, renderer in renderers.items():
                            result = renderer.render(camera, method, backend, measure=False)
                            found[depth]["times"].append(count_pass_ms(result))
                for depth, row in found.items():
                    rows[f"{depth}/{method}/{backend}"] = {
                        "depth": depth, "method": method, "backend": backend, "wrong_outside_band": row["wrong"],
                        "negative_counts": row["negative"], "count_pass_ms_median": float(np.median(row["times"])),
                        "frames": len(row["times"]), "views_with_errors": row["per_view"]}
    finally:
        for renderer in renderers.values():
            renderer.release()
    return {"scene": name, "triangles": int(len(bake.faces)), "views": len(cameras),
            "compared_pixels": int(sum((((t.classes == LIT) | (t.classes == SHADOWED)) & ~t.band).sum()
                                       for t in truths)), "rows": rows}


def crowd_views(size, count):
    with tempfile.TemporaryDirectory() as folder:
        files, roles, lights, centre, radius = fill.crowd(Path(folder))
        bake = svgeom.bake(files, lights, roles=roles, cull=False, clamp=False)
    return bake, fill.views(centre, radius, count, size, inside=False)


def compare_view(name, size):
    spec = compare.SCENES[name]
    bake = svgeom.bake([str(ROOT / m) for m in spec["meshes"]], [spec["light"]])
    camera = Camera(np.array(spec["eye"], float), np.array(spec["target"], float), np.array(spec["up"], float),
                    spec["fov"], *size)
    return bake, [camera]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="480x270")
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--baked-caps", action="store_true",
                        help="draw the bake's own caps, not the fans over the silhouette")
    parser.add_argument("--output", default=str(ROOT / "bench" / "results" / "depth.json"))
    args = parser.parse_args()
    drawlist.FAN_CAPS = not args.baked_caps
    size = tuple(int(v) for v in args.size.split("x"))
    started = time.perf_counter()
    scenes = [measure("crowd (plain bake)", *crowd_views(size, args.views))]
    scenes += [measure(name, *compare_view(name, size)) for name in compare.SCENES]
    print(f"{'scene':20s} {'method':>12s} {'backend':>8s}   {'wrong out of band':>17s}   {'negative':>13s}"
          f"   {'count pass ms (median)':>22s}")
    print(f"{'':20s} {'':>12s} {'':>8s}   {'raster / snapped':>17s}   {'raster / snap':>13s}   "
          f"{'raster / snapped':>22s}")
    for scene in scenes:
        for method in METHODS:
            for backend in BACKENDS:
                a, b = (scene["rows"][f"{depth}/{method}/{backend}"] for depth in DEPTHS)
                print(f"{scene['scene']:20s} {method:>12s} {backend:>8s}   "
                      f"{a['wrong_outside_band']:>8d} / {b['wrong_outside_band']:<6d}   "
                      f"{a['negative_counts']:>6d} / {b['negative_counts']:<4d}   "
                      f"{a['count_pass_ms_median']:>9.1f} / {b['count_pass_ms_median']:<6.1f} "
                      f"({b['count_pass_ms_median'] / max(a['count_pass_ms_median'], 1e-9):.2f}x)")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.machine(), "gl": gl_info(), "size": size, "views": args.views,
                               "caps": "baked" if args.baked_caps else "fans",
                               "seconds": time.perf_counter() - started, "scenes": scenes}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
