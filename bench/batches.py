"""The snapped pipeline's passes drawn in batches (``svrender.passes._batches``) against each range drawn
whole, with llvmpipe's own depth beside them: the z-fail count pass, and the whole frame (depth + ambient,
count, lit), of ``bench/compare.py``'s zdm2 and zdm2-sun views and of 4 of ``bench/fill.py``'s crowd views
(480×270), per backend. The settings take turns frame by frame in one process (the machine's slow spells
fall on all alike); the counts and images of the batched and the whole draws are compared on every view of
the first round (they must be equal).

Run: ``.venv/bin/python bench/batches.py [--frames N] [--sizes 4000,8000,16000]``; prints a table and writes
``bench/results/batches.json``.
"""

import argparse
import json
import platform
from pathlib import Path

import numpy as np

import depth
from svrender import passes
from svrender.renderer import Renderer

ROOT = Path(__file__).resolve().parent.parent
WHOLE = 10**12  # a batch size no draw reaches: every range drawn whole


def views(name):
    return depth.crowd_views((480, 270), 4) if name == "crowd" else depth.compare_view(name, (480, 270))


def measure(name: str, sizes, frames: int) -> dict:
    """{backend: {"count" / "frame": {setting: [ms]}}, "equal_counts": bool} for one scene: about ``frames``
    frames a setting, its views taking turns."""
    bake, cameras = views(name)
    rounds = max(1, frames // len(cameras))
    renderers = {mode: Renderer(bake, mode) for mode in ("rasterised", "snapped")}
    settings = {"rasterised (llvmpipe's own depth)": ("rasterised", WHOLE),
                "snapped, each range whole": ("snapped", WHOLE),
                **{f"snapped, batches of {size}": ("snapped", size) for size in sizes}}
    default = passes.SNAPPED_BATCH_TRIANGLES
    result = {"equal_counts": True}
    try:
        for backend in ("counter", "stencil"):
            times = {part: {setting: [] for setting in settings} for part in ("count", "frame")}
            for mode, _ in settings.values():
                renderers[mode].render(cameras[0], "zfail", backend, measure=False)  # warm
            for round_ in range(rounds):
                for camera in cameras:
                    counts = {}
                    for setting, (mode, size) in settings.items():
                        passes.SNAPPED_BATCH_TRIANGLES = size
                        frame = renderers[mode].render(camera, "zfail", backend, measure=False)
                        times["count"][setting].append(depth.count_pass_ms(frame))
                        times["frame"][setting].append(frame.stats.frame.wall_ms)
                        if mode == "snapped" and not round_:
                            counts[setting] = (frame.counts.copy(), frame.image.copy())
                    first = next(iter(counts.values()), None)
                    result["equal_counts"] &= all(np.array_equal(first[0], c) and np.array_equal(first[1], i)
                                                  for c, i in counts.values())
            result[backend] = times
    finally:
        passes.SNAPPED_BATCH_TRIANGLES = default
        for renderer in renderers.values():
            renderer.release()
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24, help="frames a setting and scene")
    batch = passes.SNAPPED_BATCH_TRIANGLES
    parser.add_argument("--sizes", default=f"{batch // 2},{batch},{2 * batch}")
    parser.add_argument("--scenes", default="zdm2,zdm2-sun,crowd")
    parser.add_argument("--output", default=str(ROOT / "bench" / "results" / "batches.json"))
    args = parser.parse_args()
    sizes = [int(size) for size in args.sizes.split(",")]
    report = {"machine": platform.machine(), "batch_triangles_default": passes.SNAPPED_BATCH_TRIANGLES,
              "frames": args.frames, "scenes": {}}
    for name in args.scenes.split(","):
        measured = measure(name, sizes, args.frames)
        rows = {}
        for backend in ("counter", "stencil"):
            rows[backend] = {}
            for part, label in (("count", "count pass"), ("frame", "whole frame")):
                times = measured[backend][part]
                print(f"{name}, z-fail, {backend}: {label}, median of {len(next(iter(times.values())))} frames")
                rows[backend][part] = depth.relative_rows(times, "rasterised (llvmpipe's own depth)")
        print(f"{name}: counts and images of the batched and the whole draws equal: {measured['equal_counts']}")
        report["scenes"][name] = {"equal_counts": measured["equal_counts"], "rows": rows}
        if not measured["equal_counts"]:
            raise SystemExit(f"{name}: the batched draws changed a count")
    out = Path(args.output)
    out.write_text(json.dumps(report, indent=1))
    print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")


if __name__ == "__main__":
    main()
