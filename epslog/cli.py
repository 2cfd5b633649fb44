"""The ``epslog`` command line: thin click commands over :mod:`epslog.api`.

Each command parses its options, calls one library function, and turns an
:class:`~epslog.errors.EpslogError` into ``Error: <message>`` on stderr with
the error's exit code (see :mod:`epslog.errors`).  Heavy libraries are
imported inside the commands, so ``epslog --help`` starts fast.
"""

from __future__ import annotations

import functools
from pathlib import Path

import click

from . import __version__
from .errors import EpslogError

METHOD_CHOICES = ("implicit", "euler")
SCENARIO_CHOICES = ("paper", "parking", "lane_change")


class CLIError(click.ClickException):
    """A :class:`click.ClickException` carrying the exit code of an EpslogError."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def reports_errors(func):
    """Turn library errors into one ``Error:`` line and a documented exit code."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except EpslogError as exc:
            raise CLIError(str(exc), exc.exit_code) from None

    return wrapper


params_option = click.option(
    "--params",
    "params_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Parameter file (TOML) over the built-in preset.",
)
method_option = click.option(
    "--method",
    type=click.Choice(METHOD_CHOICES),
    default="implicit",
    show_default=True,
    help="Discretization: implicit super-twisting (no chattering) or forward Euler (the paper's).",
)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="epslog")
def cli() -> None:
    """Estimate driver torque, shaft velocity and rack force from EPS testbed logs.

    Exit codes: 0 success, 1 a --fail-if gate failed, 2 usage error,
    3 the input cannot be processed, 4 an output cannot be written.
    """


rrd_option = click.option(
    "--rrd",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write a Rerun recording (.rrd) of the run, to open with the Rerun viewer.",
)
spawn_option = click.option(
    "--spawn", is_flag=True, help="Open the run in the Rerun viewer (a temporary .rrd unless --rrd is given)."
)


def _viewer_target(rrd: Path | None, spawn: bool, log: Path) -> Path | None:
    """Where the recording goes: --rrd, or a temporary file for --spawn alone."""
    if rrd is not None or not spawn:
        return rrd
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="epslog-"))
    return folder / f"{Path(log).stem}.rrd"


@cli.command()
@click.argument("log", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Estimate table to write: .parquet or .csv.")
@params_option
@method_option
@rrd_option
@spawn_option
@reports_errors
def estimate(log: Path, output: Path | None, params_path: Path | None, method: str, rrd: Path | None,
             spawn: bool) -> None:
    """Run the observers over LOG and write the estimates to OUTPUT (and/or a Rerun recording)."""
    from .api import estimate_file

    if output is None and rrd is None and not spawn:
        raise click.UsageError("give -o/--output, --rrd or --spawn: there is nothing to write")
    target = _viewer_target(rrd, spawn, log)
    result = estimate_file(log, output=output, params=params_path, method=method, rrd=target)
    log_ = result.log
    written = ", ".join(str(p) for p in (output, target) if p is not None)
    click.echo(f"{written}: {len(log_)} samples, {log_.duration:.3f} s, method {method}", err=True)
    if spawn:
        from .outputs.rrd import open_viewer

        open_viewer(target)


@cli.command()
@click.argument("log", type=click.Path(path_type=Path))
@params_option
@method_option
@reports_errors
def view(log: Path, params_path: Path | None, method: str) -> None:
    """Run the observers over LOG and open the result in the Rerun viewer (desktop).

    The recording is written to a temporary file, which is kept for the
    viewer to read; its path is printed.
    """
    from .api import estimate_file
    from .outputs.rrd import open_viewer

    target = _viewer_target(None, True, log)
    estimate_file(log, params=params_path, method=method, rrd=target)
    click.echo(f"{target}: opening the Rerun viewer", err=True)
    open_viewer(target)


@cli.command()
@click.option("--scenario", type=click.Choice(SCENARIO_CHOICES), default="paper", show_default=True,
              help="paper: section IV of the paper; parking: lock to lock at standstill; "
                   "lane_change: double lane change at 100 km/h.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Log to write: .parquet or .csv.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sensor noise.")
@click.option("--duration", type=float, default=None, help="Length in seconds (default: the scenario's).")
@params_option
@reports_errors
def simulate(scenario: str, output: Path, seed: int, duration: float | None, params_path: Path | None) -> None:
    """Simulate a scenario with known ground truth and write it as a log."""
    from .api import simulate_file

    result = simulate_file(output, scenario=scenario, seed=seed, params=params_path, duration=duration)
    click.echo(f"{output}: scenario {scenario}, {len(result.log)} samples, seed {seed}", err=True)


@cli.command("params")
@params_option
@reports_errors
def show_params(params_path: Path | None) -> None:
    """Print the effective parameter set as a TOML parameter file."""
    from .params import load_params

    click.echo(load_params(params_path).to_toml(), nl=False)


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="epslog")
