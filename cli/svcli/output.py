"""Terminal output shared by the commands: aligned tables, JSON, and a progress bar on a terminal only."""

import json
import sys
from pathlib import Path

import click

from svgeom.errors import BadInput


def table(rows: list[tuple], title: str | None = None) -> str:
    """Two or more columns, left-aligned first column, right-aligned others."""
    rows = [tuple(str(cell) for cell in row) for row in rows]
    widths = [max(len(row[i]) for row in rows if len(row) > i) for i in range(max(map(len, rows)))]
    lines = [title] if title else []
    for row in rows:
        cells = [row[0].ljust(widths[0])] + [cell.rjust(widths[i + 1]) for i, cell in enumerate(row[1:])]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)


def typed(name: str) -> bool:
    """Whether the running command's parameter ``name`` was given on the command line (not click's
    default): what lets a flag override a scene file's setting only when the user asked for it."""
    return click.get_current_context().get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE


def emit_json(data) -> None:
    click.echo(json.dumps(data, indent=2, sort_keys=False, default=float))


class Progress:
    """A progress callback ``(stage, done, total)`` that shows each stage as a ``click.progressbar`` on
    stderr — from the stage's start, item by item (meshes read, objects welded, lights baked) — on a
    terminal only: piped or redirected, it prints nothing."""

    def __init__(self, enabled: bool | None = None):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.stage, self.bar, self.shown = None, None, 0

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if stage != self.stage:
            self.close()
            self.stage, self.shown = stage, 0
            self.bar = click.progressbar(length=max(total, 1), label=f"{stage:12s}", file=sys.stderr,
                                         show_pos=True, width=30)
            self.bar.render_progress()
        if done > self.shown:
            self.bar.update(done - self.shown)
            self.shown = done
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.render_finish()
            self.bar, self.stage = None, None


def check_output(output, inputs=()) -> None:
    """Refuse, before any work, an output whose directory is missing or that would overwrite an input."""
    check_outputs([output], inputs)


def check_outputs(outputs, inputs=()) -> None:
    """Refuse, before any work, named outputs (None: not requested) whose directory is missing, that name
    the same file twice, or that would overwrite an input."""
    seen = {}
    sources = {Path(source).resolve(): source for source in inputs if Path(source).exists()}
    for output in outputs:
        if not output:
            continue
        path = Path(output)
        directory = path.parent if str(path.parent) else Path(".")
        if not directory.is_dir():
            raise BadInput(f"{path}: directory {directory} does not exist")
        resolved = path.resolve()
        if resolved in seen:
            raise BadInput(f"{path}: named as two outputs ({seen[resolved]} and {output}); give each its own file")
        seen[resolved] = output
        if resolved in sources:
            raise BadInput(f"{path}: is also an input ({sources[resolved]}); refusing to overwrite it")


def bake_inputs(bake_file) -> list:
    """A bake file and the meshes it records: what no output of a command reading it may overwrite."""
    from svgeom.bakefile import recorded_sources

    return [bake_file, *recorded_sources(bake_file)] if Path(bake_file).is_file() else [bake_file]
