"""``svkit web`` (the three.js viewer of a bake) and ``svkit web-check`` (its mask, drawn by Chromium)."""

import json
import tempfile

import click
import numpy as np

from .output import bake_inputs, check_outputs
from .render_cmd import _npy_bytes, load_checked, make_camera, view_options


@click.command()
@click.argument("bake_file", metavar="FILE.svb", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False), help="Directory to create.")
@view_options
def web(bake_file, output, eye, target, up, fov, size, near, mesh_dir):
    """Write a self-contained web viewer of FILE.svb: index.html, the bake as svkit's glTF layout, the
    svkit-three.js loader and three.js (vendored, MIT). It draws the baked volumes with WebGL2 stencil
    operations (z-fail against an infinite far plane), with orbit controls and a light switcher; the camera
    options set its first view. Serve the directory with any static server, e.g.
    python -m http.server -d DIR 8000, and open http://localhost:8000/."""
    from svrender.webviewer import viewer_summary, write_viewer

    bake = load_checked(bake_file, mesh_dir)
    camera = make_camera(bake, eye, target, up, fov, size, near)
    write_viewer(bake, output, camera)
    summary = viewer_summary(output)
    click.echo(f"wrote {output}/ ({len(summary['files'])} files, {summary['bytes']} bytes, "
               f"{summary['lights']} lights)")
    click.echo(f"view it: python -m http.server -d {output} 8000, then open http://localhost:8000/")


@click.command("web-check")
@click.argument("bake_file", metavar="FILE.svb", type=click.Path(dir_okay=False))
@view_options
@click.option("--light", "light", type=int, default=0, show_default=True, help="Light index of the mask.")
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False),
              help="MASK.npy: the browser's H×W uint8 mask (255 no geometry, 1 shadowed, 0 lit).")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
def web_check(bake_file, eye, target, up, fov, size, near, mesh_dir, light, mask_path, as_json):
    """Draw light LIGHT's shadow mask of FILE.svb in headless Chromium (the web viewer, WebGL2 on
    SwiftShader) and compare it with CPU ray casting, pixel by pixel outside the 1-px boundary band, as
    verify-render does; exit 1 on any mismatch."""
    from svgeom.bakefile import write_atomic
    from svgeom.errors import BadInput
    from svrender.verify import compare, ground_truth
    from svrender.webviewer import browser_mask, write_viewer

    check_outputs([mask_path], bake_inputs(bake_file))
    bake = load_checked(bake_file, mesh_dir)
    if not 0 <= light < len(bake.volumes):
        raise BadInput(f"light index {light} out of range (the bake has {len(bake.volumes)} lights)")
    camera = make_camera(bake, eye, target, up, fov, size, near)
    with tempfile.TemporaryDirectory(prefix="svkit-web-") as folder:
        write_viewer(bake, f"{folder}/viewer", camera)
        mask, info = browser_mask(f"{folder}/viewer", camera, light)
    if mask_path:
        write_atomic(mask_path, _npy_bytes(mask))
    report = {"light": light, "browser": info, **compare(mask, ground_truth(bake, camera, light))}
    report["ok"] = report["mismatches"] == 0 and report["compared"] > 0
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(f"browser: {info['renderer']}, {info['stencilBits']} stencil bits; light {light}, "
                   f"{camera.width}x{camera.height}: {report['compared']} pixels compared, {report['shadowed']} "
                   f"shadowed, {report['band']} in the band, {report['mismatches']} mismatches")
        click.echo("OK: the browser's mask equals ray casting outside the boundary band" if report["ok"] else
                   "FAIL: the browser's mask differs from ray casting" if report["compared"] else
                   "FAIL: no pixel to compare")
        if mask_path:
            click.echo(f"wrote {mask_path} ({int(np.count_nonzero(mask == 1))} shadowed pixels)")
    if not report["ok"]:
        click.get_current_context().exit(1)


COMMANDS = [web, web_check]
