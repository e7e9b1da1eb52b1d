"""Fill benchmark for culling and clamping: fill without and with them, over many views, and the masks.

Four scenes are built from shipped meshes (written to a temporary folder as PLY files):

  (a) crowd    — 100 copies of spot.obj on a large ground, a low directional light;
  (b) single   — the bunny (16k triangles, open and non-manifold) 0.6 over a ground box, a point light;
  (c) room     — a closed room of six walls (receivers only: with the light inside, they cannot shadow
                 anything in it) with furniture casters — a cabinet, a table and two chairs on legs, a wall
                 shelf, a cow —, a point light near the ceiling;
  (d) foliage  — open cards (single quads: c_e = ±1; back-to-back pairs: ±2) over a ground, directional.

For each scene and each of 20 orbit views: ``fill.volume_fragments`` of the count pass (every volume
triangle it draws, rasterised with the depth test off, weighted by multiplicity; method ``--method``,
default auto, chosen per bake and view) for the plain bake and for the bake with culling and clamping
(and receiver culling at render time), their ratio, and how the two shadow masks compare on receiver
pixels, outside and inside the 1-pixel shadow-boundary band (inside it, the two volumes' edges are the
same planes rasterised from different vertices, so a pixel whose centre lies on the boundary can flip),
each also against ray casting, so that a difference shows which render is wrong.

    .venv/bin/python bench/fill.py [--size 480x270] [--views 20] [--method auto|zpass|zfail|zpass-offset]

Prints a table and writes ``bench/results/fill.json`` (``--output`` elsewhere).
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

import svgeom
from svrender import Camera
from svrender.renderer import Renderer
from svrender.verify import LIT, SHADOWED, ground_truth

ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT / "data" / "meshes"


def _save(folder: Path, name: str, mesh: trimesh.Trimesh) -> Path:
    path = folder / f"{name}.ply"
    mesh.export(str(path))
    return path


def _shipped(name: str, size: float) -> trimesh.Trimesh:
    """A shipped mesh scaled to ``size`` (largest extent), resting on y = 0, centred in x and z."""
    mesh = trimesh.load(str(MESHES / name), force="mesh", process=False)
    mesh.apply_scale(size / mesh.extents.max())
    low, high = mesh.bounds
    mesh.apply_translation([-(low[0] + high[0]) / 2, -low[1], -(low[2] + high[2]) / 2])
    return mesh


def _box(extents, centre) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return mesh


def crowd(folder: Path):
    rng = np.random.default_rng(1)
    base = _shipped("spot.obj", 1.0)
    files, roles = [_save(folder, "ground", _box((40, 0.2, 40), (0, -0.1, 0)))], ["receiver"]
    for i in range(100):
        cow = base.copy()
        cow.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), (0, 1, 0)))
        cow.apply_translation([rng.uniform(-15, 15), 0, rng.uniform(-15, 15)])
        files.append(_save(folder, f"cow{i:03d}", cow))
        roles.append("both")
    return files, roles, [(0.6, 0.35, 0.25, 0.0)], (0.0, 0.0, 0.0), 22.0


def single(folder: Path):
    bunny = _shipped("bunny.ply", 2.0)
    bunny.apply_translation([0, 0.6, 0])  # over the ground box
    files = [_save(folder, "bunny", bunny), _save(folder, "ground", _box((8, 0.5, 8), (0, -0.25, 0)))]
    return files, [CASTER_ROLE, "receiver"], [(1.5, 5.0, 1.0, 1.0)], (0.0, 0.5, 0.0), 7.0


def room(folder: Path):
    files, roles = [], []
    for name, extents, centre in (("floor", (10, 0.2, 10), (0, -0.1, 0)), ("ceiling", (10, 0.2, 10), (0, 4.1, 0)),
                                  ("wall_w", (0.2, 4, 10), (-5.1, 2, 0)), ("wall_e", (0.2, 4, 10), (5.1, 2, 0)),
                                  ("wall_n", (10, 4, 0.2), (0, 2, -5.1)), ("wall_s", (10, 4, 0.2), (0, 2, 5.1))):
        files.append(_save(folder, name, _box(extents, centre)))  # one receiver box per wall: tighter reach
        roles.append("receiver")
    furniture = [((1.6, 0.8, 1.0), (-2.5, 0.4, -2.0)),  # a cabinet on the floor
                 ((2.5, 0.08, 1.2), (1.5, 0.9, -1.5))]  # a table top on four legs
    furniture += [((0.08, 0.86, 0.08), (1.5 + dx, 0.43, -1.5 + dz)) for dx in (-1.1, 1.1) for dz in (-0.5, 0.5)]
    for cx, cz in ((1.5, -0.3), (1.5, -2.7)):  # two chairs: seat, back, four legs
        furniture += [((0.5, 0.06, 0.5), (cx, 0.48, cz)), ((0.5, 0.6, 0.06), (cx, 0.81, cz + 0.22 * np.sign(cz)))]
        furniture += [((0.05, 0.45, 0.05), (cx + dx, 0.225, cz + dz)) for dx in (-0.2, 0.2) for dz in (-0.2, 0.2)]
    furniture += [((2.0, 0.05, 0.4), (-2.0, h, 4.75)) for h in (1.4, 2.2)]  # a wall shelf: two boards
    for i, (extents, centre) in enumerate(furniture):
        files.append(_save(folder, f"furniture{i:02d}", _box(extents, centre)))
        roles.append(CASTER_ROLE)
    cow = _shipped("spot.obj", 1.2)
    cow.apply_translation([-1.0, 0.0, 1.5])
    files.append(_save(folder, "cow", cow))
    roles.append(CASTER_ROLE)
    return files, roles, [(0.5, 3.7, 0.3, 1.0)], (0.0, 1.2, 0.0), 4.0


def foliage(folder: Path):
    rng = np.random.default_rng(2)
    files, roles = [_save(folder, "ground", _box((20, 0.2, 20), (0, -0.1, 0)))], ["receiver"]
    quad = np.array([[-0.5, 0, 0], [0.5, 0, 0], [0.5, 1, 0], [-0.5, 1, 0]], float)
    for i in range(60):
        angle = rng.uniform(0, np.pi)
        rotation = trimesh.transformations.rotation_matrix(angle, (0, 1, 0))[:3, :3]
        corners = quad @ rotation.T * rng.uniform(0.8, 1.6) + [rng.uniform(-7, 7), rng.uniform(0, 0.5),
                                                                 rng.uniform(-7, 7)]
        faces = [[0, 1, 2], [0, 2, 3]]
        if i % 3 == 0:  # a back-to-back card: c_e = ±2 on its outline
            faces += [[0, 2, 1], [0, 3, 2]]
        card = trimesh.Trimesh(corners, faces, process=False)
        files.append(_save(folder, f"card{i:02d}", card))
        roles.append("both")
    return files, roles, [(0.4, 0.5, 0.3, 0.0)], (0.0, 0.5, 0.0), 12.0


#: The counting method measured: "auto" (what ``svkit render`` draws by default: z-pass where it is provably
#: safe, else z-fail) or a fixed one; each bake gets its own choice per view.
METHOD = "auto"
#: The role of the casters of scenes (b) and (c): "caster" as the issue names them (they cast, and their
#: own pixels are not receivers), or "both" (they also receive, so their volumes must keep the stretch
#: between caster and receiver: no near plane).
CASTER_ROLE = "caster"
SCENES = {"crowd": crowd, "single": single, "room": room, "foliage": foliage}
TARGETS = {"crowd": 7.0, "single": 10.0, "room": 3.0, "foliage": None}


def views(centre, radius, count, size, inside: bool):
    """``count`` orbit cameras around ``centre`` (inside a room: from its middle, looking outward)."""
    width, height = size
    cameras = []
    for i in range(count):
        angle = 2 * np.pi * i / count
        elevation = 0.25 + 0.5 * ((i * 7) % count) / count
        if inside:
            eye = np.array(centre) + [1.5 * np.cos(angle), 0.6 * elevation, 1.5 * np.sin(angle)]
            target = np.array(centre) + [4 * np.cos(angle + 2.5), -1.0, 4 * np.sin(angle + 2.5)]
        else:
            eye = np.array(centre) + radius * np.array([np.cos(angle), elevation, np.sin(angle)])
            target = np.array(centre)
        cameras.append(Camera(eye, target, (0, 1, 0), 55, width, height))
    return cameras


def count_fill(stats) -> int:
    return sum(p.fill.volume_fragments for p in stats.passes_named("count"))


def measure(name, size, count):
    with tempfile.TemporaryDirectory() as folder:
        files, roles, lights, centre, radius = SCENES[name](Path(folder))
        started = time.perf_counter()
        plain = svgeom.bake(files, lights, roles=roles, cull=False, clamp=False)
        plain_s = time.perf_counter() - started
        started = time.perf_counter()
        reduced = svgeom.bake(files, lights, roles=roles)
        reduced_s = time.perf_counter() - started
        reduction = reduced.volumes[0].stats["reduction"]
        rows = []
        with Renderer(plain) as before, Renderer(reduced) as after:
            for camera in views(centre, radius, count, size, inside=(name == "room")):
                a = before.render(camera, METHOD)
                b = after.render(camera, METHOD)
                truth = ground_truth(plain, camera)
                receivers = (truth.classes == LIT) | (truth.classes == SHADOWED)
                differ = receivers & (a.mask != b.mask)
                expected = (truth.classes == SHADOWED).astype(np.uint8)
                outside = receivers & ~truth.band
                rows.append({
                    "fill_plain": count_fill(a.stats), "fill_reduced": count_fill(b.stats),
                    "receiver_pixels": int(receivers.sum()),
                    "mask_identical": bool(not (differ & ~truth.band).any()),
                    "differing_pixels_outside_band": int((differ & ~truth.band).sum()),
                    "differing_pixels_in_boundary_band": int((differ & truth.band).sum()),
                    "plain_wrong_vs_ray_casting": int((outside & (a.mask != expected)).sum()),
                    "reduced_wrong_vs_ray_casting": int((outside & (b.mask != expected)).sum()),
                    "frame_ms_plain": a.stats.frame.wall_ms, "frame_ms_reduced": b.stats.frame.wall_ms,
                    "casters_skipped_in_view": b.stats.lights[0].casters_skipped,
                })
    ratios = np.array([r["fill_plain"] / max(r["fill_reduced"], 1) for r in rows])
    return {
        "scene": name, "triangles": int(len(plain.faces)), "objects": len(plain.object_names),
        "views": len(rows), "bake_plain_s": plain_s, "bake_reduced_s": reduced_s, "reduction": reduction,
        "median_ratio": float(np.median(ratios)), "min_ratio": float(ratios.min()),
        "masks_identical": all(r["mask_identical"] for r in rows),
        "band_pixels_differing": int(sum(r["differing_pixels_in_boundary_band"] for r in rows)),
        "pixels_differing_outside_band": int(sum(r["differing_pixels_outside_band"] for r in rows)),
        "plain_wrong": int(sum(r["plain_wrong_vs_ray_casting"] for r in rows)),
        "reduced_wrong": int(sum(r["reduced_wrong_vs_ray_casting"] for r in rows)),
        "target": TARGETS[name], "per_view": rows,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="480x270")
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--scenes", default=",".join(SCENES))
    parser.add_argument("--caster-role", choices=["caster", "both"], default="caster",
                        help="role of the casters in scenes (b) and (c)")
    parser.add_argument("--method", choices=["auto", "zpass", "zfail", "zpass-offset"], default="auto",
                        help="counting method whose fill is measured")
    parser.add_argument("--output", default=str(ROOT / "bench" / "results" / "fill.json"))
    args = parser.parse_args()
    global CASTER_ROLE, METHOD
    CASTER_ROLE, METHOD = args.caster_role, args.method
    size = tuple(int(v) for v in args.size.split("x"))
    results = [measure(name, size, args.views) for name in args.scenes.split(",")]
    print(f"{'scene':8s} {'tris':>8s} {'objects':>7s} {'culled reach/occl':>17s} {'clamped':>7s} "
          f"{'median fill ratio':>17s} {'min':>6s} {'target':>6s} {'differ (out/in band)':>20s} "
          f"{'wrong vs rays (plain/reduced)':>29s}")
    for r in results:
        red = r["reduction"]
        target = "-" if r["target"] is None else f">={r['target']:g}x"
        print(f"{r['scene']:8s} {r['triangles']:8d} {r['objects']:7d} "
              f"{red['culled_by_reach']:>8d}/{red['culled_by_occlusion']:<8d} {red['clamped_casters']:7d} "
              f"{r['median_ratio']:16.2f}x {r['min_ratio']:5.2f}x {target:>6s} "
              f"{r['pixels_differing_outside_band']:>11d}/{r['band_pixels_differing']:<8d} "
              f"{r['plain_wrong']:>14d}/{r['reduced_wrong']:<14d}")
    out = Path(args.output)
    out.write_text(json.dumps({"size": size, "views": args.views, "method": METHOD, "backend": "stencil",
                               "caster_role": CASTER_ROLE, "results": results}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
