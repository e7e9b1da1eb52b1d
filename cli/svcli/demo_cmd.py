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


def _vector(scene_path, value, name, length):
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (length,) or not np.all(np.isfinite(array)):
        raise BadInput(f"{scene_path}: {name} must be {length} finite numbers")
    return array


def read_scene(path: Path) -> dict:
    """A scene description, validated: meshes (paths relative to the file), lights, camera, image size."""
    try:
        scene = json.loads(path.read_text())
    except FileNotFoundError:
        raise BadInput(f"{path}: no such scene file") from None
    except (OSError, ValueError) as error:
        raise BadInput(f"{path}: not a valid scene description ({error})") from None
    try:
        if not isinstance(scene, dict):
            raise ValueError("expected a JSON object")
        meshes = scene["meshes"]
        if not isinstance(meshes, list) or not meshes or not all(isinstance(m, str) for m in meshes):
            raise ValueError("meshes must be a non-empty list of paths")
        lights = [_vector(path, light, "each light", 4) for light in scene["lights"]]
        view = scene["camera"]
        camera = {name: _vector(path, view[name], f"camera.{name}", 3) for name in ("eye", "target", "up")}
        camera["fov"] = float(view["fov"])
        size = [int(v) for v in scene.get("size", [960, 540])]
        if len(size) != 2:
            raise ValueError("size must be [width, height]")
    except (KeyError, TypeError, ValueError) as error:
        raise BadInput(f"{path}: not a valid scene description ({type(error).__name__}: {error})") from None
    return {"meshes": [str((path.parent / mesh).resolve()) for mesh in meshes], "lights": lights,
            "camera": camera, "size": size}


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
    view = scene["camera"]
    camera = Camera(view["eye"], view["target"], view["up"], view["fov"], *scene["size"])  # validates first
    result = svgeom.bake(scene["meshes"], scene["lights"], progress=Progress())
    out_dir.mkdir(parents=True, exist_ok=True)
    result.save(out_dir / "demo.svb")
    click.echo(bake_table(result))
    click.echo(f"\nwrote {out_dir / 'demo.svb'}")
    rendered = render_files(result, camera, image=out_dir / "demo.png", stats=out_dir / "demo-stats.json")
    click.echo("\n" + stats_table(rendered.stats))
    click.echo(f"wrote {out_dir / 'demo.png'} and {out_dir / 'demo-stats.json'}")


COMMANDS = [demo]
