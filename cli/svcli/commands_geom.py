"""Geometry commands: bake, inspect, verify, export."""

import time
from dataclasses import replace
from pathlib import Path

import click

import svgeom
from svgeom.errors import BadInput
from svgeom.export import GLTF_SUFFIXES, export_volumes
from svgeom.gltf_scene import punctual_lights
from svgeom.intake import DEFAULT_WELD_TOL, MAX_TRIANGLES, load_scene
from svgeom.lights import Light
from svgeom.scene import SCENE_ROLE, read_scene
from svgeom.verify import all_agree, enough_compared, verify_bake

from .output import Progress, bake_inputs, check_output, emit_json, table, typed


def bake_table(bake) -> str:
    """The statistics of a bake as the table ``svkit bake`` and ``svkit inspect`` print."""
    stats = bake.statistics
    intake, valence = stats["intake"], stats["edges"]["by_valence"]
    rows = [
        ("triangles in", intake["triangles_in"]),
        ("vertices in / welded", f"{intake['vertices_in']} / {intake['welded_vertices']}"),
        ("dropped triangles (collapsed / zero-area)",
         f"{intake['dropped_collapsed'] + intake['dropped_zero_area']}"
         f" ({intake['dropped_collapsed']} / {intake['dropped_zero_area']})"),
        ("duplicate triangles (kept)", intake["duplicate_triangles"]),
        ("polygons of 4+ corners, fan-triangulated (non-convex)",
         f"{intake.get('polygons_triangulated', 0)} ({intake.get('non_convex_polygons', 0)})"),
        ("objects", intake["objects"]),
        ("edges (valence 1 / 2 / >=3)",
         f"{stats['edges']['total']} ({valence['1']} / {valence['2']} / {valence['>=3']})"),
        ("components (closed)", f"{stats['components']['total']} ({stats['components']['closed']})"),
    ]
    for name, seconds in stats.get("timings", {}).items():  # a bake in memory has them; a file does not
        rows.append((f"time {name.removesuffix('_s').replace('_', ' ')}", f"{seconds * 1000:.1f} ms"))
    out = [table(rows, "scene")]
    for index, volume in enumerate(bake.volumes):
        s = volume.stats
        histogram = " ".join(f"{m}:{c}" for m, c in s["multiplicity_histogram"].items()) or "-"
        schemes = s["schemes"]
        light_rows = [
            ("light", f"{volume.light.shown} ({volume.light.kind})"),
            ("schemes: one-sided / general components",
             f"{schemes['one_sided_components']} / {schemes['general_components']}"
             f"  ({schemes['one_sided_triangles']} / {schemes['general_triangles']} triangles)"),
            ("silhouette edges kept", s["silhouette_edges"]),
            ("side quads (with multiplicity)", s["side_quads"]),
            ("cap triangles (light / dark)", f"{s['light_cap_triangles']} / {s['dark_cap_triangles']}"),
            ("multiplicity histogram", histogram),
            ("closedness certificate", s["certificate"]),
            *reduction_rows(s.get("reduction")),
            *([("time volume / certificate",
                f"{s['time_volume_s'] * 1000:.1f} / {s['time_certificate_s'] * 1000:.1f} ms")] if "time_volume_s" in s
              else []),
        ]
        out.append(table(light_rows, f"light {index}"))
    return "\n\n".join(out)


def reduction_rows(reduction) -> list[tuple]:
    """Culling and clamping figures of one light, for the bake table."""
    if not reduction:
        return []
    return [
        ("culled casters (no receiver reached / in shadow)",
         f"{reduction['culled_by_reach']} / {reduction['culled_by_occlusion']}"),
        *([("culled casters outside the spot's cone", reduction["culled_by_cone"])]
          if reduction.get("culled_by_cone") else []),
        ("clamped casters (with a near plane)",
         f"{reduction['clamped_casters']} ({reduction.get('near_clamped_casters', 0)})"),
        ("volume triangles (plain -> culled and clamped)",
         f"{reduction['volume_triangles_plain']} -> {reduction['volume_triangles']}"),
    ]


def bake_summary(bake) -> dict:
    return {
        "inputs": bake.inputs,
        "parameters": bake.parameters,
        "statistics": bake.statistics,
        "lights": [{**v.light.as_record(), "has_caps": v.has_caps,
                    "groups": [g._asdict() for g in v.groups], "statistics": v.stats} for v in bake.volumes],
    }


def _meshes_and_roles(meshes, casters, receivers):
    paths = list(meshes) + list(casters) + list(receivers)
    roles = ["both"] * len(meshes) + ["caster"] * len(casters) + ["receiver"] * len(receivers)
    if not paths:
        raise BadInput("no mesh given (MESH arguments, --caster or --receiver)")
    return paths, roles


@click.command()
@click.argument("meshes", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--caster", "casters", multiple=True, type=click.Path(dir_okay=False),
              help="A mesh that casts shadows but receives none. Repeatable. (A plain MESH does both.)")
@click.option("--receiver", "receivers", multiple=True, type=click.Path(dir_okay=False),
              help="A mesh that receives shadows but casts none (it gets no volume). Repeatable.")
@click.option("--light", "lights", multiple=True, metavar="X,Y,Z,W",
              help="Point light X,Y,Z,1 or directional light DX,DY,DZ,0 (toward the light). Repeatable; "
                   "added to the point and directional lights of glTF inputs (KHR_lights_punctual).")
@click.option("--spot", "spots", multiple=True, metavar="X,Y,Z,DX,DY,DZ,OUTER[,INNER]",
              help="Spot light at X,Y,Z shining along DX,DY,DZ, cone half-angles OUTER (<= 90) and INNER "
                   "(default 0) in degrees. Repeatable; added after the --light lights.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Bake file to write (.svb).")
@click.option("--no-caps", is_flag=True, help="Z-pass only: emit no light or dark caps.")
@click.option("--general", is_flag=True, help="Use the general per-triangle scheme for closed components too.")
@click.option("--cull/--no-cull", default=True, show_default=True,
              help="Drop casters wholly in shadow of others or unable to reach any receiver box.")
@click.option("--clamp/--no-clamp", default=True, show_default=True,
              help="Cut each volume beyond the farthest receiver box it reaches.")
@click.option("--weld-tol", type=float, default=DEFAULT_WELD_TOL, show_default=True,
              help="Weld tolerance, relative to the scene's bounding-box diagonal.")
@click.option("--max-triangles", type=int, default=MAX_TRIANGLES, show_default=True,
              help="Refuse inputs holding (or whose glTF nodes expand to) more triangles.")
@click.option("--scene", "scene_file", type=click.Path(dir_okay=False),
              help="A scene file (docs/SCENES.md): its meshes, roles, transforms, lights and [bake] settings; "
                   "options given here override its settings, --light and --spot add lights.")
@click.option("--jobs", type=click.IntRange(1), default=None,
              help="Bake the lights on N cores: N - 1 worker processes and this one, one core each "
                   "[default: the first two lights in this process, then, on 3 or more cores, every core if "
                   "the rest would take 0.5 s or more at that pace, else 1: one process, its kernels on every "
                   "core]; the file is the same for any N.")
@click.option("--scheduler", metavar="tcp://HOST:PORT",
              help="Bake the lights on this Dask cluster instead (started with dask scheduler / dask worker).")
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def bake(meshes, casters, receivers, lights, spots, output, no_caps, general, cull, clamp, weld_tol, max_triangles,
         scene_file, jobs, scheduler, as_json):
    """Bake exact shadow volumes of MESHES (or of a --scene) for every light into a .svb file: the lights of
    the scene file or of glTF inputs (KHR_lights_punctual point, directional and spot lights, in input and
    node order), then every --light and --spot."""
    given = {"caps": not no_caps, "general": general, "cull": cull, "clamp": clamp, "weld_tol": weld_tol,
             "max_triangles": max_triangles}
    extra = [Light.parse(v) for v in lights] + [Light.parse_spot(v) for v in spots]
    if scene_file is None:
        paths, roles = _meshes_and_roles(meshes, casters, receivers)
        check_output(output, paths)
        options = svgeom.BakeOptions(**given)
        inputs = paths
        every_light = [light for path in paths for light in punctual_lights(path)] + extra
    else:
        if meshes or casters or receivers:
            raise BadInput("--scene gives the meshes: drop the MESH arguments, --caster and --receiver")
        scene = read_scene(scene_file)
        check_output(output, [mesh.path for mesh in scene.meshes] + [scene_file])
        flags = {"caps": "no_caps", "general": "general", "cull": "cull", "clamp": "clamp", "weld_tol": "weld_tol",
                 "max_triangles": "max_triangles"}
        options = replace(scene.options, **{name: given[name] for name, flag in flags.items() if typed(flag)})
        inputs, roles = replace(scene, options=options).load(), None
        every_light = scene.lights + extra
    if not every_light:
        raise BadInput("no light: give --light X,Y,Z,W or --spot (or a glTF scene with KHR_lights_punctual lights)")
    result = svgeom.bake(inputs, every_light, options, roles=roles, progress=Progress(), jobs=jobs,
                         scheduler=scheduler)
    started = time.perf_counter()
    result.save(output)
    result.statistics["timings"]["write_s"] = time.perf_counter() - started
    if as_json:
        emit_json(bake_summary(result))
    else:
        click.echo(bake_table(result))
        click.echo(f"\nwrote {output} ({Path(output).stat().st_size} bytes)")


@click.command()
@click.argument("bake_file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print everything as JSON.")
def inspect(bake_file, as_json):
    """Show what a .svb bake file holds: inputs, parameters, statistics, index ranges per light."""
    result = svgeom.load_bake(bake_file)
    if as_json:
        emit_json(bake_summary(result))
        return
    click.echo(table([(s.path, s.sha256[:16]) for s in result.sources], "inputs (path, SHA-256 prefix)"))
    click.echo(table([(k, v) for k, v in result.parameters.items()], "\nparameters"))
    click.echo("\n" + bake_table(result))
    for index, volume in enumerate(result.volumes):
        rows = [("role", "multiplicity", "first triangle", "triangles")]
        rows += [(svgeom.volumes.ROLE_NAMES[g.role], g.multiplicity, g.start, g.count) for g in volume.groups]
        click.echo("\n" + table(rows, f"light {index} index ranges{'' if volume.has_caps else ' (no caps)'}"))


@click.command()
@click.argument("meshes", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--bake", "bake_file", required=True, type=click.Path(dir_okay=False), help="Bake file to check.")
@click.option("--scene", "scene_file", type=click.Path(dir_okay=False),
              help="The scene file the bake was made from (instead of MESHES).")
@click.option("--points", default=500, show_default=True, type=click.IntRange(1), help="Sample points per light.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Random seed for the sample points.")
@click.option("--json", "as_json", is_flag=True, help="Print the reports as JSON.")
def verify(meshes, bake_file, scene_file, points, seed, as_json):
    """Check the invariant at random points: winding number of the bake = triangles crossed toward the light.

    Give the meshes in the order they were baked (plain MESH arguments first, then casters, then receivers),
    or the --scene file they were baked from.

    Exit code 1 on any disagreement.
    """
    result = svgeom.load_bake(bake_file)
    roles = [source.role for source in result.sources if source.role != SCENE_ROLE]
    max_triangles = int(result.parameters.get("max_triangles", MAX_TRIANGLES))
    if scene_file is not None:
        if meshes:
            raise BadInput("--scene gives the meshes: drop the MESH arguments")
        scene = read_scene(scene_file)
        scene = replace(scene, options=replace(scene.options, weld_tol=result.parameters["weld_tol"],
                                               max_triangles=max_triangles)).load()
    elif len(roles) != len(meshes):
        raise BadInput(f"{bake_file}: baked from {len(roles)} meshes, {len(meshes)} given")
    else:
        scene = load_scene(list(meshes), weld_tol=result.parameters["weld_tol"], roles=roles,
                           max_triangles=max_triangles)
    reports = verify_bake(result, scene, points=points, seed=seed)
    if as_json:
        emit_json(reports)
    else:
        rows = [("light", "open edges", "points", "exact", "resampled", "compared", "shadowed", "count mismatches",
                 "shadow mismatches", "negative", "time")]
        rows += [tuple("-" if value is None else value for value in (
            r["light"], r["open_edges"], r["points"], r["decided_exactly"], r["resampled"], r["compared"],
            r["shadowed"],
            r["count_mismatches"], r["shadow_mismatches"], r["negative"])) + (f"{r['seconds']:.2f} s",)
            for r in reports]
        click.echo(table(rows))
    ok = all_agree(reports)
    if ok:
        click.echo("invariant holds at every point", err=as_json)  # with --json, stdout is the JSON alone
    elif not all(enough_compared(r) for r in reports) and all(r["count_mismatches"] == 0 for r in reports):
        click.echo("TOO FEW POINTS COMPARED: the check is inconclusive", err=True)
    else:
        click.echo("INVARIANT VIOLATED", err=True)
    if not ok:
        raise SystemExit(1)


@click.command()
@click.argument("bake_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="OUT.glb or OUT.gltf (indexed, for engines), or VOL.ply / VOL.obj (finite triangles).")
@click.option("--finite", "distance", type=float, default=None, metavar="DISTANCE",
              help="Finite triangle soup with points at infinity placed DISTANCE away (for MeshLab or Blender); "
                   "always so for .ply and .obj [default distance: 10 x scene diagonal].")
@click.option("--light", "light_indices", type=int, multiple=True, help="Export only these light indices.")
def export(bake_file, output, distance, light_indices):
    """Write baked volumes for other programs: .glb/.gltf in svkit's indexed glTF layout (scene, lights,
    per light the extended vertex buffer with points at infinity and one primitive per draw range;
    docs/FORMAT.md), or with --finite (and for .ply/.obj) as an ordinary mesh with multiplicity and role
    per face where the format allows."""
    check_output(output, bake_inputs(bake_file))
    result = svgeom.load_bake(bake_file)
    lights = list(light_indices) or None
    if Path(output).suffix.lower() in GLTF_SUFFIXES and distance is None:
        from svrender.gltf_export import export_gltf

        count = export_gltf(result, output, lights)
        click.echo(f"wrote {output} (svkit glTF layout: {count} volume triangles, points at infinity kept)")
        return
    count = export_volumes(result, output, distance, lights)
    click.echo(f"wrote {output} ({count} triangles)")


COMMANDS = [bake, inspect, verify, export]
