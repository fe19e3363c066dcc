"""The ``armtrack`` command group: shared options and error handling.

Each subcommand lives in its own module and is one library call. Domain errors
(:class:`armtrack.ArmtrackError`) become ``Error: ...`` with exit status 1; anything else is
a bug and is reported as such, with the traceback only under ``--debug``.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback

from armtrack.cli.runtime import imports_done, tune_process

tune_process()  # before numpy loads

import click

from armtrack import __version__
from armtrack.errors import ArmtrackError
from armtrack.formats.io_faults import io_fault, is_broken_pipe


#: the subcommands, in the order help lists them, and their modules (each imported when used,
#: so that ``armtrack --version`` or one stage does not load every stage's dependencies)
COMMANDS = {
    "info": "info", "import": "import_", "export": "export", "recover": "recover", "capture": "capture",
    "emulate": "emulate", "simulate": "simulate", "merge": "merge", "calibrate": "calibrate", "fuse": "fuse",
    "kinematics": "kinematics", "evaluate": "evaluate", "report": "report", "replay": "replay", "demo": "demo",
}


class ArmtrackGroup(click.Group):
    """Runs a subcommand and maps errors to one clear line and an exit status."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        import importlib

        command = importlib.import_module(f"armtrack.cli.{COMMANDS[name]}").command
        imports_done()
        return command

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ArmtrackError as e:
            if ctx.obj and ctx.obj.get("debug"):
                traceback.print_exc()
            raise click.ClickException(str(e)) from None
        except (click.ClickException, click.exceptions.Exit, click.Abort, KeyboardInterrupt):
            raise
        except OSError as e:
            if is_broken_pipe(e):
                _quiet_exit_on_broken_pipe()
            if ctx.obj and ctx.obj.get("debug"):
                traceback.print_exc()
            # a fault of the machine (full disk, permissions, a failing medium) that no stage named: still not a bug
            raise click.ClickException(str(io_fault(e))) from None
        except MemoryError:
            raise click.ClickException(
                "out of memory; process fewer topics at once or split the recording"
            ) from None
        except Exception as e:  # a bug: say so, and how to report it
            if ctx.obj and ctx.obj.get("debug"):
                traceback.print_exc()
            raise click.ClickException(
                f"internal error ({type(e).__name__}: {e}); this is a bug in armtrack "
                f"{__version__}: rerun with --debug and report the traceback"
            ) from None


@click.group(cls=ArmtrackGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="armtrack")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """Track a human arm from two body-worn 9-axis IMUs.

    Every stage reads an MCAP file (or - for stdin) and writes one (or - for stdout).
    The whole pipeline on a simulated session, ending in a report:

        armtrack demo
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


def _quiet_exit_on_broken_pipe() -> None:
    """The reader of our stdout went away (``| head``): exit quietly, as unix tools do (128 + SIGPIPE)."""
    # what is still buffered for stdout would fail again at exit: point stdout at /dev/null
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    raise SystemExit(128 + signal.SIGPIPE)


def main() -> None:
    cli(prog_name="armtrack")


if __name__ == "__main__":
    main()
