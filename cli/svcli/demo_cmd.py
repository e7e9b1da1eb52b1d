"""``svkit demo``: bake and render the bundled default scene, the job ``make demo`` runs."""

import json
from pathlib import Path

import click
import numpy as np

import svgeom
from svgeom.errors import BadInput

from .commands_geom import bake_table
from .output import Progress

DEFAULT_SCENE = Path(__file__).resolve().parents[2] / "data" / "scenes" / "demo.json"


def read_scene(path: Path) -> dict:
    """A scene description: meshes (paths relative to the file), lights, camera, image size."""
    try:
        scene = json.loads(path.read_text())
        meshes = [str((path.parent / mesh).resolve()) for mesh in scene["meshes"]]
        return {**scene, "meshes": meshes}
    except FileNotFoundError:
        raise BadInput(f"{path}: no such scene file") from None
    except (ValueError, KeyError, TypeError) as error:
        raise BadInput(f"{path}: not a valid scene description ({error})") from None


@click.command()
@click.option("--scene", "scene_path", type=click.Path(dir_okay=False, path_type=Path), default=DEFAULT_SCENE,
              show_default="data/scenes/demo.json", help="Scene description (JSON).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Directory for demo.svb, demo.png and demo-stats.json.")
def demo(scene_path, out_dir):
    """Bake the bundled default scene, print its statistics, render it to OUT/demo.png."""
    from svrender.camera import Camera

    from .render_cmd import render_files, stats_table

    scene = read_scene(scene_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = svgeom.bake(scene["meshes"], scene["lights"], progress=Progress())
    result.save(out_dir / "demo.svb")
    click.echo(bake_table(result))
    click.echo(f"\nwrote {out_dir / 'demo.svb'}")
    view = scene["camera"]
    width, height = scene.get("size", [960, 540])
    camera = Camera(np.array(view["eye"], float), np.array(view["target"], float), np.array(view["up"], float),
                    float(view["fov"]), int(width), int(height))
    rendered = render_files(result, camera, image=out_dir / "demo.png", stats=out_dir / "demo-stats.json")
    click.echo("\n" + stats_table(rendered.stats))
    click.echo(f"wrote {out_dir / 'demo.png'} and {out_dir / 'demo-stats.json'}")


COMMANDS = [demo]
