"""``svkit batch``: bake the scenes of a manifest on a Dask cluster (svgeom.batch, docs/BATCH.md)."""

import json
import time
from pathlib import Path

import click

from svgeom.errors import BadInput

from .output import table


@click.command()
@click.argument("manifest", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "outdir", required=True, type=click.Path(file_okay=False),
              help="Directory for NAME.svb per scene (created if missing).")
@click.option("--workers", type=click.IntRange(1), default=None,
              help="Worker processes of the local Dask cluster [default: every core].")
@click.option("--scheduler", metavar="tcp://HOST:PORT",
              help="Use this running Dask cluster (dask scheduler / dask worker) instead of a local one.")
@click.option("--force", is_flag=True, help="Bake every scene, also those whose inputs are unchanged.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False),
              help="REPORT.json: per task, where it ran, its time and its result.")
def batch(manifest, outdir, workers, scheduler, force, report_path):
    """Bake every scene of MANIFEST (TOML: [[scenes]] with a name and a scene file or inline meshes and
    lights) into OUTDIR/NAME.svb: each scene prepared once, its lights baked as Dask tasks. Scenes whose
    inputs, entry, options and svkit version are unchanged are skipped. Exit 1 if any scene failed."""
    from svgeom.bakefile import write_atomic
    from svgeom.batch import local_cluster, read_manifest, run_batch, stale_scenes
    from svgeom.parallel import available_cores, dask_client

    if workers is not None and scheduler is not None:
        raise BadInput("--workers sizes the local cluster: drop it with --scheduler")
    scenes = read_manifest(manifest)
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise BadInput(f"{out}: exists and is not a directory")
    if report_path is not None and not Path(report_path).resolve().parent.is_dir():
        raise BadInput(f"{report_path}: directory {Path(report_path).parent} does not exist")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    stale = stale_scenes(scenes, out, force)
    cluster = client = None
    try:
        if stale and scheduler is None:
            cluster = local_cluster(workers or available_cores())
            client = dask_client(cluster.scheduler_address)
        elif stale:
            client = dask_client(scheduler)
        where = "" if not stale else f", on {scheduler or f'a local cluster of {len(cluster.workers)} workers'}"
        click.echo(f"{len(scenes)} scenes ({len(stale)} to bake){where}", err=True)
        records = run_batch(scenes, out, client, stale,
                            on_result=lambda r: click.echo(f"  {r['scene']}: {r['result']}", err=True))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    summary = [r for r in records if r["task"] == "scene"]
    rows = [("scene", "lights", "result", "seconds")]
    rows += [(r["scene"], r["lights"], r["result"], f"{r['seconds']:.2f}") for r in summary]
    click.echo(table(rows))
    failed = [r for r in summary if r["result"].startswith("error")]
    counts = {kind: sum(r["result"] == kind for r in summary) for kind in ("baked", "skipped")}
    click.echo(f"{counts['baked']} baked, {counts['skipped']} skipped, {len(failed)} failed in "
               f"{time.perf_counter() - started:.1f} s")
    if report_path:
        write_atomic(report_path, json.dumps({"manifest": str(manifest), "outdir": str(out), "tasks": records},
                                             indent=1).encode())
    if failed:
        click.get_current_context().exit(1)


COMMANDS = [batch]
