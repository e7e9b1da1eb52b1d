"""The ``svkit`` command: a click group whose commands are thin over the svgeom / svrender APIs.

Every SvkitError (bad input, bad file, missing GL library) and every OS error on a named file becomes one
line on stderr and exit code 2, with no traceback. ``main`` is the installed ``svkit`` program.
"""

import atexit
import gc
import importlib
import os
import signal
import sys

import click

from svgeom.errors import SvkitError


def _exit_on_terminate(signum, frame):
    """SIGTERM ends the command like Ctrl-C: through every ``finally``, so no temporary file is left."""
    sys.exit(128 + signum)


#: Which module defines each command: a command's module is imported only when it runs (or for the help
#: listing), so ``svkit bake`` does not pay for the renderer's imports. ``tests/test_cli.py`` checks that
#: every module's ``COMMANDS`` are exactly these.
COMMAND_MODULES = {
    "bake": "commands_geom", "inspect": "commands_geom", "verify": "commands_geom", "export": "commands_geom",
    "render": "render_cmd", "verify-render": "render_cmd", "compare": "compare_cmd", "demo": "demo_cmd",
    "web": "web_cmd", "web-check": "web_cmd", "batch": "batch_cmd",
}


class SvkitGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMAND_MODULES)

    def get_command(self, ctx, name):
        if name not in COMMAND_MODULES:
            return None
        module = importlib.import_module(f"{__package__}.{COMMAND_MODULES[name]}")
        return next(command for command in module.COMMANDS if command.name == name)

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


def main():
    """The ``svkit`` program: ``cli``, in a process that skips the cyclic garbage collector's walks at exit.

    While Python shuts down it runs full collections over every object still alive, and a command that ran a
    kernel has numba's and LLVM's hundred thousand of them: ~0.3 s of a one-light ``svkit bake`` of
    icosphere(8) + floor that ends in ~2.5 s (``bench/perlight.py`` measures the whole bake). Freezing the
    heap in the last exit handler (the first registered runs last, after every other one, temporary files'
    included) leaves the objects to reference counting only; nothing still needs collecting by then. Only
    the program does this: ``cli`` called in-process (the tests' ``CliRunner``) keeps its collector."""
    atexit.register(gc.freeze)
    cli(prog_name="svkit")
