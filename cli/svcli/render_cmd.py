"""``svkit render`` and ``svkit verify-render``: thin click commands over ``svrender``.

Everything here is parsing and printing; ``render_files`` (used by ``render`` and by ``make demo``) and
``svrender.verify.verify_render`` do the work and can be called from Python. Errors are svkit errors
(BadInput, BadFile, GLUnavailable), which the ``svkit`` group prints as one line with exit code 2.
"""

import io
import json
from pathlib import Path

import click
import numpy as np

from svgeom.bakefile import write_all_atomic
from svgeom.errors import BadInput
from svgeom.gltf_scene import find_camera
from svgeom.lights import parse_numbers
from svrender import BACKENDS, METHODS
from svrender.renderer import DEPTH_MODES
from svrender.techniques import REQUIRED, TECHNIQUES, owner_of

from .output import Progress, bake_inputs, check_outputs, typed

#: The CLI flag of each technique option (``svrender.techniques``); method and backend have defaults of
#: their own, so they only go to the techniques that take them.
OPTION_FLAGS = {"size": "--shadowmap-size", "bias": "--bias", "slope_bias": "--slope-bias", "pcf": "--pcf",
                "plane": "--plane", "method": "--method", "backend": "--backend"}
ALWAYS_GIVEN = ("method", "backend")
CAMERA_HELP = "Default: a camera framing the scene from light 0's side."


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def parse_vector(text, name: str):
    return None if text is None else parse_numbers(text, 3, f"--{name}", "X,Y,Z")


def parse_size(text):
    try:
        width, height = (int(part) for part in str(text).lower().split("x"))
    except ValueError:
        raise BadInput(f"--size {text!r}: expected WxH, e.g. 640x480") from None
    if not (0 < width <= 16384 and 0 < height <= 16384):
        raise BadInput(f"--size {text!r}: width and height must be in 1..16384")
    return width, height


def make_camera(bake, eye, target, up, fov, size, near, scene_camera=None):
    """The camera from CLI values (``svrender.camera.camera_for`` fills in what is not given); with
    ``scene_camera`` (``--camera NAME|INDEX``) a glTF camera of the bake's inputs gives eye, target, up and
    field of view (``--size`` and ``--near`` still apply)."""
    from svrender.camera import camera_for
    from svrender.scenes import camera_of

    if scene_camera is not None:
        if eye is not None or target is not None or up is not None:
            raise BadInput("--camera gives the eye, target and up: drop --eye, --target and --up")
        chosen = find_camera([source.path for source in bake.sources], scene_camera)
        return camera_of(chosen, parse_size(size), near)
    if not 0 < fov < 180:  # also catches NaN
        raise BadInput(f"--fov {fov}: must be in (0, 180) degrees")
    return camera_for(bake, parse_vector(eye, "eye"), parse_vector(target, "target"), parse_vector(up, "up"),
                      fov, parse_size(size), near)


def load_checked(bake_file, mesh_dir=None):
    """The bake, its inputs found (beside it, where they were, or in ``mesh_dir``) and unchanged."""
    import svgeom

    bake = svgeom.load_bake(bake_file)
    bake.check_inputs(mesh_dir)
    return bake


def technique_options(technique: str, values: dict) -> dict:
    """The options given on the command line (``values``: None where a flag was not given) that
    ``technique`` takes, checked against the registry: a flag of another technique, or a required one
    missing, is one line naming the flag."""
    spec = TECHNIQUES[technique]
    options = {}
    for name, value in values.items():
        if value is None or (name in ALWAYS_GIVEN and name not in spec.options):
            continue
        if name not in spec.options:
            raise BadInput(f"{OPTION_FLAGS[name]} applies to --technique {' or '.join(owner_of(name))}")
        options[name] = value
    missing = [OPTION_FLAGS[name] for name, default in spec.options.items()
               if default is REQUIRED and name not in options]
    if missing:
        raise BadInput(f"--technique {technique} needs {', '.join(missing)}")
    return options


def render_files(bake, camera, image=None, mask=None, counts=None, stats=None, lights=None,
                 technique="volumes", options=None, mirror=None, mirror_opacity=None, depth="auto", label=None,
                 progress=None):
    """Render and write whichever outputs are named (atomically); returns the RenderResult.

    ``technique``: a name in ``svrender.TECHNIQUES`` with its ``options`` (e.g. method and backend for
    volumes, size/bias/slope_bias/pcf for shadowmap, plane for planar); ``mirror``: a plane (4,) for a
    planar reflection on any technique."""
    from svrender import Renderer
    from svrender.compare import labelled, render_technique

    with Renderer(bake, depth, progress) as renderer:
        result = render_technique(renderer, camera, technique, lights=lights, mirror=mirror,
                                  mirror_opacity=mirror_opacity, **(options or {}))
    picture = result.image if label is None else labelled(result.image, frame_label(result.stats, technique)
                                                             if label == "auto" else label)
    outputs = {image: lambda: _png_bytes(picture), mask: lambda: _npy_bytes(result.mask),
               counts: lambda: _npy_bytes(result.counts),
               stats: lambda: json.dumps(result.stats.to_dict(), indent=2, default=float).encode()}
    write_all_atomic({path: encode() for path, encode in outputs.items() if path})
    return result


def frame_label(stats, technique: str) -> str:
    """``--label auto``: what the frame shows — technique, counting method or map, lights, size."""
    lights = stats.lights
    how = ", ".join(sorted({light.shows for light in lights}))
    width, height = stats.size
    return (f"svkit {technique} ({how}) · {len(lights)} light{'s' if len(lights) != 1 else ''} · "
            f"{width}×{height}")


def stats_table(stats) -> str:
    lines = [f"{'pass':<14}{'light':>6}{'method':>14}{'draws':>7}{'gpu ms':>10}{'wall ms':>10}"
             f"{'vol frags':>12}{'updates':>12}"]
    for p in stats.passes:
        updates = None if p.fill is None else p.fill.count_updates
        lines.append(f"{p.name:<14}{_cell(p.light):>6}{_cell(p.method):>14}{p.draw_calls:>7}"
                     f"{p.gpu_ms:>10.2f}{p.wall_ms:>10.2f}{_cell(p.fragments):>12}{_cell(updates):>12}")
    frame = stats.frame
    depth = f", {stats.settings['depth']} depth" if "depth" in stats.settings else ""
    lines.append(f"frame: {frame.draw_calls} draw calls, {frame.gpu_ms:.2f} ms GPU, "
                 f"{frame.wall_ms:.2f} ms wall ({stats.gl['GL_RENDERER']}{depth})")
    lines += [light.summary(stats.settings) for light in stats.lights]
    if stats.mirror is not None:
        m = stats.mirror
        lines.append(f"mirror: {m.triangles} triangles, {m.pixels} pixels, opacity {m.opacity}")
    lines += [f"warning: {warning}" for warning in stats.warnings]
    return "\n".join(lines)


def _cell(value) -> str:
    return "" if value is None else str(value)


VIEW_OPTIONS = [
    click.option("--eye", metavar="X,Y,Z", help=f"Eye position. {CAMERA_HELP}"),
    click.option("--target", metavar="X,Y,Z", help="Point looked at (default: the scene's centre)."),
    click.option("--up", metavar="X,Y,Z", help="Up direction (default 0,1,0)."),
    click.option("--fov", type=float, default=45.0, show_default=True, help="Vertical field of view, degrees."),
    click.option("--size", default="640x480", show_default=True, metavar="WxH", help="Image size in pixels."),
    click.option("--near", type=float, default=None,
                 help="Near plane distance (default: 1% of the eye–target distance)."),
    click.option("--mesh-dir", type=click.Path(file_okay=False),
                 help="Where to look for the bake's meshes (by name) if they are neither beside the bake nor "
                      "where they were baked."),
]


def view_options(function):
    """The camera's options (eye, target, up, fov, size, near), shared by every command that draws."""
    for option in reversed(VIEW_OPTIONS):
        function = option(function)
    return function


def camera_options(function):
    options = [
        *VIEW_OPTIONS,
        click.option("--method", type=click.Choice(list(METHODS)), default="auto",
                     show_default=True, help="Counting method (auto: z-pass when provably safe, else z-fail)."),
        click.option("--backend", type=click.Choice(list(BACKENDS)), default="stencil", show_default=True,
                     help="8-bit stencil, or an R32F float counter (no wrap)."),
        click.option("--light", "lights", type=int, multiple=True, help="Light indices to draw (default: all)."),
        click.option("--depth", type=click.Choice(list(DEPTH_MODES)), default="auto", show_default=True,
                     help="Depth of the shadow-volume passes: snapped (from the snapped triangles that decide "
                          "coverage; exact counts on llvmpipe), rasterised (the rasteriser's own), auto "
                          "(snapped on llvmpipe)."),
    ]
    for option in reversed(options):
        function = option(function)
    return function


def scene_settings(scene_file, bake, camera_values: dict, render_values: dict, scene_camera=None):
    """(camera, method, backend, depth) from a scene file's ``[render]`` table and cameras, where the
    command line did not give them (``camera_values``: eye, target, up, fov, size, near; ``render_values``:
    method, backend, depth — each as given, with click's defaults)."""
    from svgeom.scene import read_scene
    from svrender.scenes import checked_settings, scene_view

    scene = read_scene(scene_file)
    settings = checked_settings(scene)
    chosen = {name: value if typed(name) else getattr(settings, name) for name, value in render_values.items()}
    size = parse_size(camera_values["size"]) if typed("size") else None
    if any(typed(name) for name in ("eye", "target", "up", "fov")):
        if scene_camera is not None:
            raise BadInput("--camera gives the eye, target and up: drop --eye, --target, --up and --fov")
        values = dict(camera_values, size=camera_values["size"] if typed("size") else "x".join(map(str, settings.size)))
        camera = make_camera(bake, **values)
    else:
        camera = scene_view(scene, bake, scene_camera, size, camera_values["near"])
    return camera, chosen["method"], chosen["backend"], chosen["depth"]


def baked_scene(scene_file):
    """A scene file baked in memory (``svkit render --scene`` without a bake file)."""
    import svgeom
    from svgeom.scene import read_scene

    scene = read_scene(scene_file)
    if not scene.lights:
        raise BadInput(f"{scene_file}: the scene has no [[lights]] to bake")
    return svgeom.bake(scene.load(), scene.lights, scene.options)


@click.command()
@click.argument("bake_file", metavar="[FILE.svb]", required=False, type=click.Path(dir_okay=False))
@camera_options
@click.option("--scene", "scene_file", type=click.Path(dir_okay=False),
              help="A scene file (docs/SCENES.md): its camera and [render] settings, where not given here; "
                   "without FILE.svb, the scene is baked in memory first.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="IMAGE.png to write.")
@click.option("--mask", type=click.Path(dir_okay=False),
              help="MASK.npy: H×W uint8, row 0 at the top; 255 no geometry, 1 shadowed from light 0, 0 lit.")
@click.option("--counts", type=click.Path(dir_okay=False), help="COUNTS.npy: H×W int32 counts of light 0.")
@click.option("--stats", type=click.Path(dir_okay=False), help="STATS.json: per-pass fill, times, methods.")
@click.option("--technique", type=click.Choice(list(TECHNIQUES)), default="volumes", show_default=True,
              help="; ".join(f"{t.name}: {t.summary}" for t in TECHNIQUES.values()) + ".")
@click.option("--shadowmap-size", type=int, default=None, help="Shadow map N×N (per cube face) [default: 1024].")
@click.option("--bias", type=float, default=None, help="Shadow-map constant bias, in texels [default: 1].")
@click.option("--slope-bias", type=float, default=None,
              help="Shadow-map slope-scaled bias, in texels per unit tan(angle), times (PCF radius + 1) [default: 1].")
@click.option("--pcf", type=int, default=None, help="PCF kernel N (N×N taps): 1, 3 or 5 [default: 3].")
@click.option("--plane", metavar="A,B,C,D", help="Receiver plane Ax+By+Cz+D=0 of --technique planar.")
@click.option("--mirror", metavar="A,B,C,D", help="A planar mirror: the scene triangles on this plane reflect.")
@click.option("--mirror-opacity", type=float, default=None,
              help="How much of the mirror's own surface shows over the reflection (default 0.25).")
@click.option("--camera", "scene_camera", metavar="NAME|INDEX",
              help="A perspective camera of the bake's glTF inputs, by name or index (instead of --eye).")
@click.option("--quiet", is_flag=True, help="Print nothing.")
@click.option("--json", "as_json", is_flag=True, help="Print the render statistics as JSON (instead of the table).")
@click.option("--label", metavar="TEXT|auto",
              help="Write TEXT along the image's top (auto: technique, method, lights and size).")
def render(bake_file, eye, target, up, fov, size, near, mesh_dir, method, backend, lights, depth, scene_file, output,
           mask, counts, stats, technique, shadowmap_size, bias, slope_bias, pcf, plane, mirror, mirror_opacity,
           scene_camera, quiet, as_json, label):
    """Render FILE.svb (or a --scene) headless (stencil shadow volumes by default); write IMAGE.png (and mask,
    counts, stats).

    --mask is light 0's: 255 no geometry, 1 shadowed, 0 lit (shadow maps: PCF shadow fraction > 0.5;
    planar: only the receiver plane is shadowed)."""
    from svrender.planar import parse_plane

    if bake_file is None and scene_file is None:
        raise BadInput("nothing to render: give FILE.svb or --scene SCENE.toml")
    if Path(output).suffix.lower() != ".png":
        raise BadInput(f"{output}: the image is written as PNG; name it .png")
    check_outputs([output, mask, counts, stats], bake_inputs(bake_file) if bake_file else [scene_file])
    bake = load_checked(bake_file, mesh_dir) if bake_file else baked_scene(scene_file)
    if scene_file is None:
        camera = make_camera(bake, eye, target, up, fov, size, near, scene_camera)
    else:
        camera, method, backend, depth = scene_settings(
            scene_file, bake, {"eye": eye, "target": target, "up": up, "fov": fov, "size": size, "near": near},
            {"method": method, "backend": backend, "depth": depth}, scene_camera)
    options = technique_options(technique, {"size": shadowmap_size, "bias": bias, "slope_bias": slope_bias,
                                            "pcf": pcf, "plane": plane, "method": method, "backend": backend})
    if "plane" in options:
        options["plane"] = parse_plane(options["plane"], "plane")
    result = render_files(bake, camera, output, mask, counts, stats, list(lights) or None, technique=technique,
                          options=options, mirror=None if mirror is None else parse_plane(mirror, "mirror"),
                          mirror_opacity=mirror_opacity, depth=depth, label=label,
                          progress=None if quiet or as_json else Progress())
    if as_json:
        click.echo(json.dumps(result.stats.to_dict(), indent=2, default=float))
    elif not quiet:
        click.echo(stats_table(result.stats))
        click.echo(f"wrote {output}")


@click.command("verify-render")
@click.argument("bake_file", metavar="FILE.svb", type=click.Path(dir_okay=False))
@camera_options
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def verify_render_cmd(bake_file, eye, target, up, fov, size, near, mesh_dir, method, backend, lights, depth,
                      as_json):
    """Compare a render's shadow mask with CPU ray casting, pixel by pixel; exit 1 on any mismatch outside
    the boundary band (pixels whose 3×3 neighbourhood crosses a shadow or depth boundary)."""
    from svrender.verify import verify_render

    bake = load_checked(bake_file, mesh_dir)
    camera = make_camera(bake, eye, target, up, fov, size, near)
    report = verify_render(bake, camera, method, backend, list(lights) or None, depth, progress=Progress())
    if as_json:
        click.echo(json.dumps(report, indent=2, default=float))
    else:
        spots = any("outside_cone" in e for e in report["lights"])
        cone_header = f"{'outside cone':>14}{'lit there':>11}" if spots else ""
        click.echo(f"{'light':<6}{'method':>14}{'compared':>10}{'shadowed':>10}{'band':>8}{'away':>8}"
                   f"{'mismatches':>12}{'negative':>10}{cone_header}")
        for e in report["lights"]:
            cone = f"{e.get('outside_cone', '-'):>14}{e.get('lit_outside_cone', '-'):>11}" if spots else ""
            click.echo(f"{e['light']:<6}{e['method']:>14}{e['compared']:>10}{e['shadowed']:>10}{e['band']:>8}"
                       f"{e['faces_away']:>8}{e['mismatches']:>12}{e['negative_outside_band']:>10}{cone}")
        lit_outside = sum(e.get("lit_outside_cone", 0) for e in report["lights"])
        if report["ok"]:
            click.echo(f"OK: no mismatching pixel outside the boundary band ({report['compared']} compared)")
        elif report["mismatches"] or report["negative_outside_band"] or lit_outside:
            click.echo(f"FAIL: {report['mismatches']} mismatching pixels, {report['negative_outside_band']} "
                       f"negative counts and {lit_outside} pixels lit outside a spot's cone, outside the "
                       "boundary band")
        else:
            click.echo("FAIL: no pixel to compare for some light (is the eye inside a mesh, the near plane "
                       "beyond the scene, the light on a surface, so that every shadow ray grazes it, or a spot's "
                       "cone outside the view?)")
    if not report["ok"]:
        click.get_current_context().exit(1)


COMMANDS = [render, verify_render_cmd]
