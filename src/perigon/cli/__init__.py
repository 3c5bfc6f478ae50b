"""The `perigon` command line: thin commands (parse, call, print), loaded lazily.

Each command lives in its own module of this package and is imported only when it runs, so that
`perigon --help` stays fast (no NumPy/SciPy/Matplotlib import). Errors of the user's input are one
line on stderr and exit status 2; a solver that does not converge, a device that fails or an output
that cannot be written exits 1; Ctrl-C exits 130, SIGTERM 143.
"""
from __future__ import annotations

import importlib

import click

#: command name -> (module in perigon.cli, attribute, one-line help shown by `perigon --help`)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "demo": ("demo_cmd", "demo", "The main job: simulate, calibrate (pec, radius, tracker, combined), validate, report."),
    "reproduce": ("reproduce_cmd", "reproduce", "The paper's section IV experiments in simulation, beside its numbers."),
    "robots": ("robots_cmd", "robots", "List the built-in robots."),
    "fk": ("fk_cmd", "fk", "Forward kinematics: flange pose for joint angles in degrees."),
    "simulate": ("simulate_cmd", "simulate", "Simulate a PEC calibration session (true world + acquisition)."),
    "plan": ("plan_cmd", "plan", "Plan poses and table placements that maximise observability (O1, O5)."),
    "acquire": ("acquire_cmd", "acquire", "Run the acquisition on a rig (real drivers, simulated or replayed); resumable."),
    "calibrate": ("calibrate_cmd", "calibrate", "Identify the kinematic parameters (pec, radius, tracker, ...)."),
    "montecarlo": ("montecarlo_cmd", "montecarlo", "Distribution of validation errors over many simulated seeds."),
    "validate": ("validate_cmd", "validate", "Position errors of a calibrated model at laser-tracker points."),
    "report": ("report_cmd", "report", "The HTML report of a calibrated model (and held-out tracker points)."),
    "iso9283": ("iso9283_cmd", "iso9283", "ISO 9283 test poses for a robot, and AP, RP, AD from measured poses."),
    "export": ("export_cmd", "export", "Export a (calibrated) model as URDF, JSON or a DH table (CSV)."),
    "compensate": ("compensate_cmd", "compensate",
                   "Joint angles (deg) and nominal-controller poses (mm, deg) reaching target poses."),
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(f"{__name__}.{module}"), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, help_) for name, (_, _, help_) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="perigon")
def cli() -> None:
    """perigon: kinematic calibration of industrial robots by the Perigon Error Close method.

    Files and flags use millimetres and degrees. Start with `perigon demo`.
    """
    from ..chain_links import urdf_links

    urdf_links(None, None)          # each command's own --base-link / --tip-link only


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns the exit status.

    Every run goes through `_lifecycle.guarded`: SIGTERM and SIGHUP end it as Ctrl-C does (clean-ups
    run; exit 128 + signal), a file-size limit is an error rather than a kill, and on any exit the
    output locks are released, temporaries removed and worker processes stopped."""
    import sys

    from . import _lifecycle

    args = sys.argv[1:] if argv is None else list(argv)
    if not args:
        # bare `perigon`: the help, on stdout, as `perigon --help` prints it (not an error)
        with cli.make_context("perigon", ["--help"], resilient_parsing=True) as ctx:
            click.echo(ctx.get_help())
        return 0
    from ..fileio import Terminated

    with _lifecycle.guarded():
        try:
            return _run(args)
        except Terminated as exc:          # a second signal while the first was being reported
            return 128 + exc.signum
        except KeyboardInterrupt:
            return 130


def _run(args: list[str]) -> int:
    from ..errors import AcquisitionError, InputError, OutputError, SolverError
    from ..fileio import Terminated

    try:
        # make_context + invoke rather than cli.main: click's main turns Ctrl-C into Abort after
        # printing an empty line, and the interrupted run must say one line only
        with cli.make_context("perigon", args) as ctx:
            rv = cli.invoke(ctx)
    except click.exceptions.Exit as exc:
        return _exit(exc.exit_code)
    except Terminated as exc:
        click.echo(f"perigon: terminated ({_signal_name(exc.signum)})", err=True)
        return _exit(128 + exc.signum)
    except click.exceptions.Abort:
        click.echo("perigon: interrupted", err=True)
        return _exit(130)
    except click.ClickException as exc:
        click.echo(f"perigon: error: {exc.format_message()}", err=True)
        return _exit(2 if isinstance(exc, click.UsageError) else exc.exit_code)
    except InputError as exc:
        click.echo(f"perigon: error: {_one_line(exc)}", err=True)
        return _exit(2)
    except OutputError as exc:
        click.echo(f"perigon: error: {_one_line(exc)}; nothing was written (a previous file of that name "
                   "is unchanged)", err=True)
        return _exit(1)
    except (SolverError, AcquisitionError) as exc:
        click.echo(f"perigon: {_one_line(exc)}", err=True)
        return _exit(1)
    except KeyboardInterrupt:
        click.echo("perigon: interrupted", err=True)
        return _exit(130)
    except BrokenPipeError:
        return _exit(0)
    except OSError as exc:             # an input or output failed half-way: one line, no traceback
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        click.echo(f"perigon: error: {where}{exc.strerror or exc}", err=True)
        return _exit(1)
    except MemoryError:
        click.echo("perigon: error: out of memory", err=True)
        return _exit(1)
    return _exit(rv if isinstance(rv, int) else 0)


def _signal_name(signum: int) -> str:
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _exit(code: int | None) -> int:
    """The console-script wrapper passes main()'s return value to sys.exit."""
    return 0 if code is None else int(code)
