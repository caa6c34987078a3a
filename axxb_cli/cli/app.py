"""The ``axxb`` command group (the entry point is :func:`axxb_cli.cli.main.main`).

Exit codes: 0 success; 1 a data, solver or output error (one line ``axxb: error: ...`` on
stderr, no traceback unless ``--debug``); 2 a usage error (reported by click); 3 ``solve``:
an answer written in full whose verdict ``--fail-on`` refuses (default: unusable); 130 when
interrupted (Ctrl-C), with no partial output. An unexpected exception is reported as an
internal error on one line with a hint to rerun with ``--debug``.

Only click is imported here and in the command modules' top level: numpy, scipy, pandas
and rosbags are imported inside the commands, so ``axxb --help`` stays fast.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Sequence
from typing import Any

import click

from axxb_cli import __version__
from axxb_cli.cli import console
from axxb_cli.cli.compare_cmd import compare
from axxb_cli.cli.inspect_cmd import export, inspect
from axxb_cli.cli.simulate_cmd import simulate
from axxb_cli.cli.solve_cmd import solve
from axxb_cli.core.limits import LimitError
from axxb_cli.errors import AxxbError

EXIT_DATA_ERROR = 1
EXIT_INTERRUPTED = 130


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _startup_handler() -> Any:
    """The entry point's exit-at-once SIGINT handler when it is installed, else None."""
    from axxb_cli.cli import main as entry

    try:
        current = signal.getsignal(signal.SIGINT)
    except ValueError:  # pragma: no cover - not the main thread
        return None
    return current if current is entry.interrupted_at_startup else None


def _caused_by_interrupt(err: BaseException) -> bool:
    """True when a KeyboardInterrupt is in the exception's cause / context chain."""
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def _quiet_interrupts(startup_handler: Any) -> None:
    """A second Ctrl-C while reporting the first: exit at once, without a traceback."""
    if startup_handler is not None:
        signal.signal(signal.SIGINT, startup_handler)


class AxxbGroup(click.Group):
    """A click group that maps exceptions to the documented exit codes and messages."""

    debug: bool = False

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        self.debug = False
        code = 0
        startup_handler = _startup_handler()
        saved_stdout = sys.stdout
        try:
            if startup_handler is not None:
                # from here on Ctrl-C raises KeyboardInterrupt, so that temporary files
                # are removed on the way out (write_atomic)
                signal.signal(signal.SIGINT, signal.default_int_handler)
            console.guard_stdout()
            result = super().main(
                args=args,
                prog_name=prog_name or "axxb",
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
            if isinstance(result, int) and not isinstance(result, bool):
                code = result  # click.exceptions.Exit (e.g. after --help) returns its code
            console.flush_stdout()
        except click.exceptions.Abort:
            _quiet_interrupts(startup_handler)
            # click turns KeyboardInterrupt / EOF into Abort (and already printed a newline).
            if self.debug:
                traceback.print_exc()
            click.echo("axxb: interrupted", err=True)
            code = EXIT_INTERRUPTED
        except KeyboardInterrupt:
            _quiet_interrupts(startup_handler)
            click.echo("\naxxb: interrupted", err=True)
            code = EXIT_INTERRUPTED
        except click.ClickException as err:
            err.show()
            code = err.exit_code
        except LimitError as err:
            # a count beyond what memory holds, found after parsing: a usage error
            message = str(err)
            if message.startswith(f"{err.option} "):
                message = message[len(err.option) + 1 :]
            click.BadParameter(message, param_hint=f"'{err.option}'").show()
            code = click.BadParameter.exit_code
        except console.StdoutError as err:
            # the result could not be written to stdout (closed, /dev/full, I/O error);
            # keep the interpreter from failing again when it flushes stdout at exit
            _silence_stdout()
            if self.debug:
                traceback.print_exc()
            click.echo(f"axxb: error: {_one_line(str(err))}", err=True)
            code = EXIT_DATA_ERROR
        except AxxbError as err:
            from axxb_cli.cli.options import flag

            if self.debug:
                traceback.print_exc()
            click.echo(f"axxb: error: {_one_line(err.render(flag))}", err=True)
            code = EXIT_DATA_ERROR
        except BrokenPipeError:
            # stdout closed early (e.g. `| head`): nothing to report; keep the interpreter
            # from complaining again when it flushes stdout at exit.
            _silence_stdout()
            code = EXIT_DATA_ERROR
        except Exception as err:
            if _caused_by_interrupt(err):
                # Ctrl-C inside an import: Python 3.11 wraps a KeyboardInterrupt raised
                # while a class is created (numpy's finfo) into a RuntimeError
                _quiet_interrupts(startup_handler)
                click.echo("\naxxb: interrupted", err=True)
                code = EXIT_INTERRUPTED
            else:
                if self.debug:
                    traceback.print_exc()
                click.echo(
                    f"axxb: internal error: {type(err).__name__}: {_one_line(str(err))} "
                    "(a bug in axxb; rerun with --debug for the traceback and report it)",
                    err=True,
                )
                code = EXIT_DATA_ERROR
        finally:
            sys.stdout = saved_stdout
            if startup_handler is not None:
                signal.signal(signal.SIGINT, startup_handler)
        if standalone_mode:
            sys.exit(code)
        return code


@click.group(
    cls=AxxbGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, "--version", prog_name="axxb", message="%(prog)s %(version)s")
@click.option("--debug", is_flag=True, help="Show Python tracebacks for errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """Hand-eye calibration AX = XB without correspondence (Ma, Li, Chirikjian).

    Solve for X, the pose of the eye (camera, sensor) in the hand (end effector) frame,
    from two pose streams or motion sets that need not correspond: CSV, ROS 1 bags,
    ROS 2 bags and MCAP.

    \b
    Examples:
      axxb simulate --seed 7 --out sim
      axxb solve sim/A.csv sim/B.csv --truth sim/truth.yaml
      axxb solve run.bag run.bag --a-frames base_link:tool0 --b-topic /camera/pose
      axxb compare --trials 20 --plot errors.png
      axxb inspect run.bag

    Run `axxb COMMAND --help` for each command's options; docs/usage.md has more.
    """
    group = ctx.command
    if isinstance(group, AxxbGroup):
        group.debug = debug


cli.add_command(solve)
cli.add_command(simulate)
cli.add_command(compare)
cli.add_command(inspect)
cli.add_command(export)


def run(argv: Sequence[str] | None = None) -> None:
    """Run the ``axxb`` group on ``argv`` (default: sys.argv) and exit with its code."""
    cli.main(args=argv, prog_name="axxb")
