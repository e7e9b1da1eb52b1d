"""``svkit compare``: exact volumes vs shadow maps against the ray-cast reference (svrender.compare)."""

import json

import click

from svgeom.bakefile import write_all_atomic
from svgeom.errors import BadInput

from .output import bake_inputs, check_outputs
from .render_cmd import camera_options, load_checked, make_camera


def _int_list(text: str, name: str) -> list[int]:
    try:
        values = [int(part) for part in str(text).split(",") if part.strip()]
    except ValueError:
        raise BadInput(f"--{name} {text!r}: expected comma-separated integers") from None
    if not values:
        raise BadInput(f"--{name} {text!r}: expected at least one value")
    return values


@click.command()
@click.argument("bake_file", metavar="BAKE.svb", type=click.Path(dir_okay=False))
@camera_options
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="SHEET.png: the contact sheet (each image above its error map).")
@click.option("--stats", "json_path", type=click.Path(dir_okay=False), help="STATS.json: the table and settings.")
@click.option("--json", "as_json", is_flag=True, help="Print the table and settings as JSON (instead of the table).")
@click.option("--sizes", default="512,1024,2048", show_default=True, help="Shadow-map sizes (N for N×N).")
@click.option("--pcf", "kernels", default="1,3,5", show_default=True, help="PCF kernels (N for N×N).")
@click.option("--bias", type=float, default=None, help="Constant shadow-map bias, in texels (default 1).")
@click.option("--slope-bias", type=float, default=None, help="Slope-scaled bias, in texels (default 1).")
@click.option("--repeats", type=int, default=3, show_default=True, help="Timed frames per technique.")
@click.option("--quiet", is_flag=True, help="Print nothing.")
def compare(bake_file, eye, target, up, fov, size, near, mesh_dir, method, backend, lights, depth, output, json_path,
            as_json, sizes, kernels, bias, slope_bias, repeats, quiet):
    """Render BAKE.svb with volumes and shadow maps (several sizes and PCF kernels) and the ray-cast
    reference; write a contact sheet and a table of wrong pixels (outside / inside the 1-px boundary band)
    and frame times. The light compared is the first --light (default 0)."""
    from svrender.compare import report_json, run_compare, sheet_png, table

    if repeats < 1:
        raise BadInput(f"--repeats {repeats}: expected at least 1")
    check_outputs([output, json_path], bake_inputs(bake_file))
    bake = load_checked(bake_file, mesh_dir)
    camera = make_camera(bake, eye, target, up, fov, size, near)
    report = run_compare(bake, camera, _int_list(sizes, "sizes"), _int_list(kernels, "pcf"), bias, slope_bias,
                         method, backend, lights[0] if lights else 0, repeats, depth)
    files = {output: sheet_png(report)}
    if json_path:
        files[json_path] = json.dumps(report_json(report), indent=2, default=float).encode()
    write_all_atomic(files)
    if as_json:
        click.echo(json.dumps(report_json(report), indent=2, default=float))
    elif not quiet:
        click.echo(table(report))
        click.echo(f"wrote {output}" + (f" and {json_path}" if json_path else ""))


COMMANDS = [compare]
