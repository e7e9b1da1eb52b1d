"""``svkit demo``: bake and render the bundled default scene, the job ``make demo`` runs."""

from importlib.resources import files
from pathlib import Path

import click

import svgeom
from svgeom.errors import BadInput
from svgeom.scene import read_scene

from .commands_geom import bake_table
from .output import Progress

#: The bundled demo scene, wherever svkit is installed (the svkit_data package is the checkout's data/).
DEFAULT_SCENE = Path(str(files("svkit_data") / "scenes" / "demo.toml"))


@click.command()
@click.option("--scene", "scene_path", type=click.Path(dir_okay=False, path_type=Path), default=DEFAULT_SCENE,
              show_default="data/scenes/demo.toml", help="Scene file (docs/SCENES.md).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Directory for demo.svb, demo.png and demo-stats.json.")
def demo(scene_path, out_dir):
    """Bake the bundled default scene, print its statistics, render it to OUT/demo.png with the scene's
    camera and render settings."""
    from svrender.scenes import checked_settings, scene_view

    from .render_cmd import render_files, stats_table

    scene = read_scene(scene_path)
    settings = checked_settings(scene)
    if not scene.lights:
        raise BadInput(f"{scene_path}: the scene has no [[lights]] to bake")
    result = svgeom.bake(scene.load(), scene.lights, scene.options, progress=Progress())
    camera = scene_view(scene, result)
    out_dir.mkdir(parents=True, exist_ok=True)
    result.save(out_dir / "demo.svb")
    click.echo(bake_table(result))
    click.echo(f"\nwrote {out_dir / 'demo.svb'}")
    rendered = render_files(result, camera, image=out_dir / "demo.png", stats=out_dir / "demo-stats.json",
                            options={"method": settings.method, "backend": settings.backend}, depth=settings.depth,
                            progress=Progress())
    click.echo("\n" + stats_table(rendered.stats))
    click.echo(f"wrote {out_dir / 'demo.png'} and {out_dir / 'demo-stats.json'}")


COMMANDS = [demo]
