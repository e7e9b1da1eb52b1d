"""The ``svkit`` command: a click group whose commands are thin over the svgeom / svrender APIs.

Every SvkitError (bad input, bad file, missing GL library) and every OS error on a named file becomes one
line on stderr and exit code 2, with no traceback.
"""

import os
import signal
import sys

import click

from svgeom.errors import SvkitError


def _exit_on_terminate(signum, frame):
    """SIGTERM ends the command like Ctrl-C: through every ``finally``, so no temporary file is left."""
    sys.exit(128 + signum)


class SvkitGroup(click.Group):
    def invoke(self, ctx):
        signal.signal(signal.SIGTERM, _exit_on_terminate)
        try:
            return super().invoke(ctx)
        except SvkitError as error:
            click.echo(f"svkit: error: {error}", err=True)
            ctx.exit(2)
        except BrokenPipeError:
            # The reader stopped (`svkit inspect ... | head`): end quietly, as Unix tools do on SIGPIPE.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            ctx.exit(128 + 13)
        except OSError as error:
            name = f"{error.filename}: " if error.filename else ""
            click.echo(f"svkit: error: {name}{error.strerror or error}", err=True)
            ctx.exit(2)


@click.group(cls=SvkitGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="svkit")
def cli():
    """svkit: exact stencil shadow volumes for any triangle mesh."""


def _register() -> None:
    from . import batch_cmd, commands_geom, compare_cmd, demo_cmd, render_cmd, web_cmd

    for module in (commands_geom, render_cmd, compare_cmd, demo_cmd, web_cmd, batch_cmd):
        for command in module.COMMANDS:
            cli.add_command(command)


_register()
