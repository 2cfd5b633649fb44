"""The ``epslog`` command line: thin click commands over the library.

Each command parses its options into its stage's frozen settings (the
registries give the choices: methods, scenarios), calls one function of
:mod:`epslog.api`, prints what it returns, and turns an
:class:`~epslog.errors.EpslogError` into ``Error: <message>`` on stderr with
the error's exit code (see :mod:`epslog.errors`).  Heavy libraries are
imported inside the commands, so ``epslog --help`` starts fast.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from pathlib import Path

import click

from .align.policies import FILL_POLICIES
from .console import DETAIL, RESULT, STYLES, WARNING, Console, Progress, color_setting, console
from .errors import EpslogError
from .io.options import FORMAT_OPTIONS, ReadOptions
from .observers.methods import DEFAULT_METHOD, METHODS
from .outputs.formats import formats_help
from .runtime import limits
from .sim.scenarios import SCENARIOS
from .sim.sensors import profiles_help
from .version import __version__


class CLIError(click.ClickException):
    """A :class:`click.ClickException` carrying the exit code of an EpslogError."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file=None) -> None:
        """``Error: <message>`` on stderr, ``Error:`` in red where colour is on."""
        click.echo(click.style("Error:", **STYLES["error"]) + f" {self.format_message()}", err=True)


def reports_errors(func):
    """Turn library errors into one ``Error:`` line and a documented exit code."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        import time

        start = time.perf_counter()
        with _library_errors():
            value = func(*args, **kwargs)
        console().echo(f"epslog {click.get_current_context().info_name}: done in {time.perf_counter() - start:.2f} s",
                       level=DETAIL)  # fmt: skip
        return value

    return wrapper


@contextlib.contextmanager
def _library_errors():
    try:
        yield
    except EpslogError as exc:
        raise CLIError(str(exc), exc.exit_code) from None
    except BrokenPipeError:  # the reader of standard output went away: stop writing, quietly, as cat does
        import os
        import sys

        from .errors import EXIT_PIPE_CLOSED

        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - the interpreter's own flush at exit goes here
        raise click.exceptions.Exit(EXIT_PIPE_CLOSED) from None


def _method_help() -> str:
    return "Estimator: " + "; ".join(f"{m.name}: {m.summary}" for m in METHODS.values()) + \
        ". The Kalman methods' noise levels come from [kalman] in --params or from the log (docs/kalman.md)."


def _vary_defaults() -> str:
    """The default keys of ``tune --vary``, by the methods that share them."""
    groups: dict[tuple, list[str]] = {}
    for m in METHODS.values():
        groups.setdefault((m.tune_table, m.default_vary), []).append(m.name)
    return "; ".join(f"{','.join(keys)} of [{table}] for {', '.join(names)}" for (table, keys), names in groups.items())


params_option = click.option(
    "--params",
    "params_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Parameter file (TOML) over the built-in preset.",
)
method_option = click.option(
    "--method",
    type=click.Choice(tuple(METHODS)),
    default=DEFAULT_METHOD,
    show_default=True,
    help=_method_help(),
)


def _count(step: int):
    """A callback adding ``step`` times the count of ``-v`` or ``-q`` to the run's verbosity."""

    def callback(ctx, param, value: int) -> None:
        ctx.ensure_object(Console).verbosity += step * value  # the group's Console, which the command inherits

    return callback


def console_options(func):
    """``-v``/``-q`` (repeatable) and ``--color/--no-color``: taken before the command's name and after it."""
    func = click.option("-v", "--verbose", count=True, expose_value=False, callback=_count(1),
                        help="Say more: how each log was read, how long it took.")(func)  # fmt: skip
    func = click.option("-q", "--quiet", count=True, expose_value=False, callback=_count(-1),
                        help="Say less: -q leaves out notes (what was written, gates that hold), -qq warnings "
                             "too; results and errors are always printed.")(func)  # fmt: skip
    return click.option("--color/--no-color", default=None, expose_value=False,
                        callback=lambda ctx, param, value: _set_color(ctx, value),
                        help="Colour the output [default: on a terminal, unless NO_COLOR is set].")(func)


def _set_color(ctx, flag: bool | None) -> None:
    if flag is not None or ctx.parent is None:  # a command's own flag overrides the one given before it
        ctx.color = color_setting(flag)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="epslog")
@console_options
def cli() -> None:
    """Estimate driver torque, shaft velocity and rack force from EPS testbed logs.

    Exit codes: 0 success, 1 a --fail-if gate failed, 2 usage error,
    3 the input cannot be processed, 4 an output cannot be written (or is
    one of the files the command reads: refused before any work),
    130 interrupted by SIGINT (Ctrl-C), 143 by SIGTERM, 141 standard
    output closed by its reader (| head).

    Results go to standard output, everything else (notes, warnings,
    errors, the progress line on a terminal) to standard error.
    Shell completion: eval "$(_EPSLOG_COMPLETE=bash_source epslog)" in
    ~/.bashrc (zsh_source, fish_source for the other shells).
    """


rrd_option = click.option(
    "--rrd",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write a Rerun recording (.rrd) of the run, to open with the Rerun viewer.",
)
#: As epslog.outputs.rrd.DEFAULT_MAX_SAMPLES (a test checks): the CLI does not import numpy to show its help.
RRD_MAX_SAMPLES = 4_000_000
rrd_max_option = click.option(
    "--rrd-max-samples", type=click.IntRange(min=100, max=limits.MAX_RRD_SAMPLES), default=RRD_MAX_SAMPLES, show_default=True, metavar="N",
    help="Longest log the recording holds sample by sample; a longer one is recorded as an overview: of each "
         "of N/6 buckets, the samples where each series has its minimum and maximum (every peak kept), as the "
         "recording's run document and a warning say.",
)  # fmt: skip
spawn_option = click.option(
    "--spawn", is_flag=True,
    help="Open the run in the Rerun viewer (a temporary .rrd unless --rrd is given, removed once the viewer is "
         "closed); exit code 4 if the viewer cannot start (no display, no viewer).",
)


@contextlib.contextmanager
def _viewer_recording(rrd: Path | None, spawn: bool, log: Path):
    """Where the recording goes, ``(path or None, temporary folder or None)``: --rrd, or a temporary file for
    --spawn alone, whose folder is removed if the block fails (else once the viewer is closed)."""
    if rrd is not None or not spawn:
        yield rrd, None
        return
    import shutil
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="epslog-"))
    try:
        yield folder / f"{Path(log).stem}.rrd", folder
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _open_viewer(target: Path, folder: Path | None) -> None:
    """Open ``target`` in the viewer; a failure to start it is one ``Error:`` line and exit code 4."""
    from .outputs.viewer import open_viewer

    with _library_errors():
        open_viewer(target, remove=folder)


def _check_outputs(outputs, **inputs) -> None:
    """Refuse, before any log is read, an output whose folder is missing or not writable, or that is one of the
    command's inputs (exit code 4): :func:`epslog.io.inputs.check_command_outputs` of ``inputs`` (the logs, the
    parameter file, the reading options, other files).

    ``None`` (not asked for) and ``-`` (standard output) pass.
    """
    from .io.inputs import check_command_outputs

    with _library_errors():
        check_command_outputs(outputs, **inputs)


@contextlib.contextmanager
def _warnings_to_stderr():
    """Print each :class:`~epslog.errors.EpslogWarning` as one ``Warning: ...`` line on stderr."""
    from .errors import EpslogWarning

    with warnings.catch_warnings():
        warnings.simplefilter("always", EpslogWarning)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, EpslogWarning):
                console().echo(f"Warning: {message}", level=WARNING, style="warning")
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def log_read_options(func):
    """Add the options that say how to read a log, and pass them on as ``read``.

    The options are ``--map FILE``, ``--rate HZ``, ``--sort`` and ``--fill``,
    which every format takes, and a flag for each format-specific option of
    :data:`epslog.io.options.FORMAT_OPTIONS` (``--time-source``,
    ``--comment``, ``--dbc FILE``, ``--can-channel N``), built from its
    declaration; the command gets them as one keyword argument ``read``, the
    reading options of :func:`epslog.io.read_log`.  A flag left out leaves
    its option's default.  Warnings about the input (a truncated MCAP file
    read up to the damage, samples sorted on request) are printed as
    ``Warning:`` lines on stderr while the command runs.
    """
    flagged = [o for o in FORMAT_OPTIONS if o.flag is not None]

    @functools.wraps(func)
    def wrapper(*args, map_path, rate, sort, fill, **kwargs):
        given = {}
        for option in flagged:
            value = kwargs.pop(option.name)
            if value is not None and value != ():
                given[option.name] = option.field_value(value)
        with _library_errors():
            read = ReadOptions(mapping=map_path, rate=rate, sort=sort, fill=fill, **given)
        with _warnings_to_stderr():
            return func(*args, read=read, **kwargs)

    options = (
        click.option("--map", "map_path", type=click.Path(dir_okay=False, path_type=Path), metavar="FILE",
                     help="Channel mapping (TOML): the file's name, unit, scale and offset of each canonical channel."),
        click.option("--rate", type=click.FloatRange(min=limits.MIN_RATE_HZ, max=limits.MAX_RATE_HZ), metavar="HZ",
                     help="Resample all channels onto a regular grid at HZ (default: the samples of wheel_velocity)."),
        click.option("--sort", is_flag=True,
                     help="Sort samples out of time order and drop duplicate timestamps (with a warning) instead of failing."),
        click.option("--fill", type=click.Choice(FILL_POLICIES),
                     help="Fill NaN or infinite values in required channels instead of failing: "
                          "interpolate linearly, or hold the last value."),
    ) + tuple(
        click.option(o.flag, o.name, type=click.Path(dir_okay=False, path_type=Path) if o.file else None,
                     metavar=o.metavar, multiple=o.multiple, help=o.help)
        for o in flagged
    )  # fmt: skip
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


def _parse_with(parser_name: str):
    """A click callback parsing each value of a multiple option with an epslog parser."""

    def callback(ctx, param, values):
        if not values:
            return ()  # nothing to parse: no need to import the parsers (numpy, for batch's early start)
        from .identify.settings import parse_fix
        from .references.settings import parse_hands_off
        from .validation.gates import parse_gate
        from .validation.settings import parse_segment, parse_tolerance

        parse = {"gate": parse_gate, "segment": parse_segment, "tolerance": parse_tolerance,
                 "hands_off": parse_hands_off, "fix": parse_fix}[parser_name]  # fmt: skip
        try:
            return tuple(parse(v) for v in values)
        except EpslogError as exc:
            raise click.BadParameter(str(exc)) from None

    return callback


def _hands_off_option(what: str = "the torque sensor's offset is measured there (eq. (1a) with T_d = 0) and "
                                   "subtracted, over the parameter file's [sensors.torsion_bar_torque] offset"):
    """``--hands-off [LOG:]START:END`` (repeatable), parsed into :class:`~epslog.references.settings.HandsOff`."""
    return click.option("--hands-off", "hands_off", multiple=True, callback=_parse_with("hands_off"),
                        metavar="[LOG:]START:END",
                        help=f"A window [s] where the hands are off the wheel (T_d = 0): {what}; for every log, or "
                             "for the log named (repeatable).")  # fmt: skip


def _sensor_settings(hands_off):
    """The :class:`~epslog.references.settings.SensorSettings` of ``--hands-off``."""
    from .references.settings import SensorSettings

    return SensorSettings(hands_off=hands_off)


@cli.command(short_help="Run the observers over LOG and write the estimates.")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True, path_type=Path), default=None,
              help="Estimates to write, the format by the suffix: " + formats_help() + ".")
@click.option("--with-inputs", is_flag=True,
              help="Also write the log's channels (the inputs as the estimator took them, and the references the "
                   "log has) beside the estimates in the -o file, on the same time base, so that one file overlays "
                   "both.")
@params_option
@method_option
@rrd_option
@rrd_max_option
@spawn_option
@_hands_off_option()
@log_read_options
@console_options
@reports_errors
def estimate(log: Path, output: Path | None, with_inputs: bool, params_path: Path | None, method: str,
             rrd: Path | None, rrd_max_samples: int, spawn: bool, hands_off, read) -> None:
    """Run the observers over LOG and write the estimates to OUTPUT (and/or a Rerun recording).

    With -o -, the CSV goes to standard output and every message to standard error.
    """
    from .api import estimate_file

    if output is None and rrd is None and not spawn:
        raise click.UsageError("give -o/--output, --rrd or --spawn: there is nothing to write")
    with _viewer_recording(rrd, spawn, log) as (target, folder):
        # without a recording, the estimates are written block by block: memory holds the log and one block
        result = estimate_file(log, output=output, params=params_path, method=method, rrd=target, read=read,
                               keep_estimates=target is not None, rrd_max_samples=rrd_max_samples,
                               sensors=_sensor_settings(hands_off), with_inputs=with_inputs)  # fmt: skip
        out = console()
        for line in result.corrections.lines():
            out.echo(line)
        log_ = result.log
        for line in _read_lines(log_.metadata):
            out.echo(f"{log}: {line}", level=DETAIL)
        written = ", ".join("standard output" if str(p) == "-" else str(p) for p in (output, target) if p is not None)
        out.echo(f"{written}: {len(log_)} samples, {log_.duration:.3f} s, method {method}")
        if log_.restarts:
            from .log import gaps_line

            out.echo(f"{written}: {gaps_line(log_.gaps())}")
        if result.clocks:
            out.echo(f"{written}: {result.clocks}")
        if spawn:
            _open_viewer(target, folder)


def _read_lines(metadata: dict) -> list[str]:
    """How a log was read (``-v``): its format, where its time and each channel came from, at what rate."""
    lines = [f"read as {metadata.get('format', '?')}"]
    time = metadata.get("time") or {}
    if time.get("label"):
        lines.append(f"time: {time['label']} [{time.get('unit') or 's'}]")
    rates = metadata.get("sample_rates") or {}
    for name, channel in (metadata.get("channels") or {}).items():
        rate = f", {rates[name]:.6g} Hz" if isinstance(rates.get(name), float) else ""
        lines.append(f"{name}: {channel.get('source', '?')} [{channel.get('unit') or channel.get('si_unit')}]{rate}")
    return lines


@cli.command(short_help="Run the observers over LOG and open the Rerun viewer.")
@click.argument("log", type=click.Path(path_type=Path))
@params_option
@method_option
@log_read_options
@console_options
@reports_errors
def view(log: Path, params_path: Path | None, method: str, read) -> None:
    """Run the observers over LOG and open the result in the Rerun viewer (desktop).

    The recording is written to a temporary folder, removed once the viewer
    is closed; its path is printed.  A viewer that cannot start (no
    display, the viewer missing, a crash at start) is an error: exit code 4,
    its reason on one line, and the folder removed.
    """
    from .api import estimate_file

    with _viewer_recording(None, True, log) as (target, folder):
        estimate_file(log, params=params_path, method=method, rrd=target, read=read)
        console().echo(f"{target}: opening the Rerun viewer")
        _open_viewer(target, folder)


@cli.command(short_help="Simulate a scenario with known ground truth as a log.")
@click.option("--scenario", type=click.Choice(tuple(SCENARIOS)), default="paper", show_default=True,
              help="; ".join(f"{s.name}: {s.description}" + (" (hands off the wheel at " + ", ".join(
                  f"{a:g}-{b:g}" for a, b in s.hands_off) + " s)" if s.hands_off else "")
                  for s in SCENARIOS.values()) + ".")  # fmt: skip
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Log to write: .parquet or .csv (one time column), or .mcap or .mf4 (each channel on its own "
                   "clock, as --sensors may give them).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sensor noise.")
@click.option("--duration", type=click.FloatRange(min=limits.MIN_SIM_DURATION_S), default=None,
              help="Length in seconds (default: the scenario's; a longer run repeats its profile); at most what fits "
                   "in memory (about 320 bytes a sample of the 1 kHz raster).")
@click.option("--noise-scale", type=click.FloatRange(min=0, max=limits.MAX_NOISE_SCALE), default=1.0, show_default=True,
              help="Multiply the standard deviation of every sensor's noise (quantisation steps kept; README).")
@click.option("--sensors", "sensors", metavar="NAME|FILE", default=None,
              help="The sensors the log is recorded through: a profile, or a TOML file of [sensors.<channel>] "
                   "tables (a table describes its channel's sensor whole; a channel without one keeps its ideal "
                   "sensor), over the [sensors.*] tables of --params. Profiles: " + profiles_help() + ".")
@click.option("--resample", type=click.FloatRange(min=limits.MIN_RATE_HZ, max=limits.MAX_RATE_HZ), default=None,
              metavar="HZ",
              help="Export the recording onto one raster of HZ by linear interpolation, as export tools do "
                   "(default: the profile's own export, if any).")
@params_option
@console_options
@reports_errors
def simulate(scenario: str, output: Path, seed: int, duration: float | None, noise_scale: float,
             sensors: str | None, resample: float | None, params_path: Path | None) -> None:
    """Simulate a scenario with known ground truth and write it as a log.

    The ground truth (driver_torque, shaft_velocity, rack_force_true) is
    written exact, on the simulation's 1 kHz raster (with the rest, on the
    export's raster, after --resample).
    """
    from .api import simulate_file

    result = simulate_file(output, scenario=scenario, seed=seed, params=params_path, duration=duration,
                           noise_scale=noise_scale, sensors=sensors, resample=resample)  # fmt: skip
    clocks = f" on {result.clocks} clocks (read back onto the wheel velocity's)" if result.clocks > 1 else ""
    console().echo(f"{output}: scenario {scenario}, {len(result.log)} samples{clocks}, seed {seed}")


@cli.command("params", short_help="Print the parameter set as a TOML parameter file, with units.")
@params_option
@console_options
@reports_errors
def show_params(params_path: Path | None) -> None:
    """Print the effective parameter set as a TOML parameter file, each key's SI unit beside it.

    \b
    The file's 'preset' key says where the keys a file leaves out come from:
      "paper"  (the default, when the key is absent) the built-in preset:
               the paper's Table I (partly inferred, docs/model.md) and
               tuned observer bounds;
      "none"   every [plant] key must be given, so that no inferred Table I
               value is used for a testbed by accident ([observer] and
               [tyre] keys left out still come from the preset).
    The file printed gives every key, with preset = "none"; --params FILE
    reads it back.
    """
    from .params import load_params

    click.echo(load_params(params_path).to_toml(), nl=False)


def _validation_options(func):
    """The options ``validate`` and ``batch`` share; the command gets them as ``settings`` and ``gates``.

    ``settings`` is the :class:`~epslog.validation.settings.ValidationSettings` of
    ``--skip``, ``--segment``, ``--tolerance``, ``--band``,
    ``--deriv-window`` and ``--deriv-order``; ``gates`` the parsed
    ``--fail-if`` conditions; ``--params`` passes through as ``params_path``.
    """

    @functools.wraps(func)
    def wrapper(*args, skip, segments, tolerances, band, deriv_window, deriv_order, gates, hands_off, **kwargs):
        from .validation.gates import check_gate_segments
        from .validation.settings import ValidationSettings

        with _library_errors():
            settings = ValidationSettings(skip=skip, segments=segments, tolerances=tolerances, band=band,
                                          deriv_window=deriv_window, deriv_order=deriv_order,
                                          sensors=_sensor_settings(hands_off))  # fmt: skip
        try:  # before any log is read: such a gate could never be checked
            check_gate_segments(gates, [s.name for s in settings.segments])
        except EpslogError as exc:
            raise click.BadParameter(str(exc), param_hint="'--fail-if'") from None
        return func(*args, settings=settings, gates=gates, **kwargs)

    options = [
        click.option("--skip", type=click.FloatRange(min=0), default=1.0, show_default=True,
                     help="Start-up transient left out of the evaluation window [s]."),
        click.option("--segment", "segments", multiple=True, callback=_parse_with("segment"),
                     metavar="[NAME=]START:END",
                     help="Also compute the metrics over this span of the log's time [s], e.g. 11:14 or "
                          "hold=11:14 (repeatable; an empty bound is open)."),
        click.option("--fail-if", "gates", multiple=True, callback=_parse_with("gate"), metavar="EXPR",
                     help="Gate: fail (exit code 1) when QUANTITY.METRIC[@SEGMENT] OP NUMBER holds, e.g. "
                          "'rack_force.nrmse > 0.05' (repeatable; OP one of < <= > >= == !=). A gate whose "
                          "quantity has no reference in the log, or whose metric is undefined, fails too."),
        click.option("--tolerance", "tolerances", multiple=True, callback=_parse_with("tolerance"),
                     metavar="QUANTITY=VALUE",
                     help="Half-width of the tolerance band of in_band and convergence_s for a quantity, in its "
                          "SI unit, e.g. rack_force=50 (repeatable)."),
        click.option("--band", type=click.FloatRange(min=0, min_open=True), default=0.05,
                     show_default=True,
                     help="Default tolerance band, as a share of the reference's largest magnitude."),
        click.option("--deriv-window", type=click.FloatRange(min=0, min_open=True, max=limits.MAX_DERIV_WINDOW_S),
                     default=0.04,
                     show_default=True,
                     help="Window of the zero-phase Savitzky-Golay filter behind T_d_ref [s] "
                          "(41 samples at 1 kHz)."),
        click.option("--deriv-order", type=click.IntRange(min=1, max=limits.MAX_DERIV_ORDER), default=3,
                     show_default=True,
                     help="Polynomial degree of that filter."),
        _hands_off_option(),
        params_option,
    ]
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


_VALIDATE_HELP = """
    \b
    References: ground truth where the log has it (a simulated log: the
    metrics are then against the simulation, and the testbed's references
    are reported beside it), else the testbed's own; every output names the
    one used for each quantity:
      rack_force      the rack_force_true channel (ground truth) if the log
                      has one, else the rack force sensor (channel
                      rack_force); with the truth, the estimate against the
                      sensor is reported as rack_force_sensor
      driver_torque   the log's driver_torque channel (simulated ground truth,
                      or a measured driver torque) if it has one, else
                      T_d_ref = J_s d(omega_s)/dt + d_s omega_s + y2 from eq.
                      (1a), through one zero-phase Savitzky-Golay filter
                      (--deriv-window, --deriv-order); with the channel, the
                      estimate against T_d_ref is reported as driver_torque_1a
                      and T_d_ref's own error against the channel beside it
      shaft_velocity  the shaft_velocity channel (ground truth) if the log has
                      one, else motor_velocity / r_m; with the truth, the
                      estimate against motor_velocity / r_m is reported as
                      shaft_velocity_motor
    A quantity without a reference is left out, and the output says why.

    \b
    Metrics, over the window from --skip seconds after the first sample to the
    last (and over each --segment): rmse, mae, max_abs, bias (mean of estimate
    - reference), nrmse (RMSE / peak-to-peak range of the reference),
    nrmse_peak (RMSE / max |reference|), r2, pearson, lag_s (by
    cross-correlation; positive: the estimate lags behind the reference),
    gain and offset (least-squares line estimate = gain * reference +
    offset), convergence_s (time from the first sample, or the segment's
    start, until |error| first stays inside the tolerance band for 1 s;
    undefined if it never does), in_band (share of samples with |error| <=
    band).
"""
_VALIDATE_EXIT = """
    \b
    Exit codes: 0 every gate holds, 1 a --fail-if gate failed (the failing
    ones are printed), 2 usage error (including a malformed --fail-if,
    --segment or --tolerance), 3 a log cannot be processed, 4 an output
    cannot be written (a missing or read-only folder is found before the
    log is read), 130 interrupted by SIGINT (Ctrl-C), 143 by SIGTERM.
"""


@cli.command(short_help="Validate the estimates of LOG against its references.",
             help="Validate the observers on LOG against its references and print the error metrics.\n"
                  + _VALIDATE_HELP + _VALIDATE_EXIT)  # fmt: skip
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Also write the metrics (and the gates) as JSON to this file; '-': print the JSON alone on "
                   "stdout, and the table and the gates' lines on stderr.")
@_validation_options
@click.option("--method", type=click.Choice((*METHODS, "all")), default=DEFAULT_METHOD, show_default=True,
              help="Estimator (see epslog estimate --help), or all: every method on the log, one table with the "
                   "best per quantity marked, and in --json one key per method; gates are checked on each.")
@rrd_option
@rrd_max_option
@spawn_option
@log_read_options
@console_options
@reports_errors
def validate(log: Path, json_path: Path | None, settings, gates, params_path: Path | None, method: str,
             rrd: Path | None, rrd_max_samples: int, spawn: bool, read) -> None:
    from .api import validate_file
    from .runtime.memory import retain_freed_memory

    _check_outputs((json_path, rrd), logs=[log], params=params_path, read=read)
    retain_freed_memory()  # the metrics' temporaries reuse freed memory rather than fault in fresh pages
    if method == "all":
        if rrd is not None or spawn:
            raise click.UsageError("--rrd and --spawn need one method, not --method all")
        _validate_all(log, json_path, gates, params=params_path, settings=settings, read=read)
        return
    with _viewer_recording(rrd, spawn, log) as (target, folder):
        text = _text_stream(json_path)
        result = validate_file(log, params=params_path, method=method, settings=settings, rrd=target, read=read,
                               rrd_max_samples=rrd_max_samples, json_path=None if text else json_path,
                               gates=gates)  # fmt: skip
        results = result.gates
        console().echo(result.format_table(), level=RESULT, err=text)
        if text:
            _json_out(json_path, result, log, {"gates": [g.to_dict() for g in results]})
        for g in results:
            if not g.failed:
                console().echo(f"gate ok: {g.message}", err=text)
        if spawn:  # after the metrics: a viewer that cannot start does not hide them
            _open_viewer(target, folder)
    _fail_on([(None, g) for g in results])


def _text_stream(json_path: Path | None) -> bool:
    """Whether the text output goes to stderr (``err=`` of click.echo): it does when the JSON takes stdout."""
    return json_path is not None and str(json_path) == "-"


def _json_out(json_path: Path | None, result, log: Path, extra: dict) -> None:
    """``--json``: write the result's JSON to the file, or print it on stdout for ``-``."""
    if json_path is None:
        return
    if _text_stream(json_path):
        from .files import json_text

        click.echo(json_text({**result.to_dict(), **extra}), nl=False)
    else:
        result.write_json(json_path, inputs=[log], extra=extra)


def _fail_on(checked) -> None:
    """Print the gates that failed, ``(method or None, GateResult)`` pairs, and exit 1 if any did."""
    failed = [(m, g) for m, g in checked if g.failed]
    for m, g in failed:
        console().echo(f"Gate failed{f' ({m})' if m else ''}: {g.message}", level=RESULT, err=True, style="fail")
    if failed:
        raise click.exceptions.Exit(1)


def _validate_all(log: Path, json_path: Path | None, gates, **options) -> None:
    """``validate --method all``: every method, one table, gates on each method."""
    from .api import compare_file
    from .validation.gates import evaluate_gates

    comparison = compare_file(log, **options)
    text = _text_stream(json_path)
    console().echo(comparison.format_table(), level=RESULT, err=text)
    checked = {m: evaluate_gates(gates, r) for m, r in comparison.results.items()}
    _json_out(json_path, comparison, log, {"gates": {m: [g.to_dict() for g in gs] for m, gs in checked.items()}})
    for m, gs in checked.items():
        for g in gs:
            if not g.failed:
                console().echo(f"gate ok ({m}): {g.message}", err=text)
    _fail_on([(m, g) for m, gs in checked.items() for g in gs])


def _log_timeout(ctx, param, value: str | None) -> float | None:
    """``--log-timeout``: seconds (0 or ``none``: no limit), ``None`` where not given (derived from each log's size)."""
    import math

    if value is None:
        return None
    if value.strip().lower() == "none":
        return 0.0
    try:
        seconds = float(value)
    except ValueError:
        seconds = math.nan
    if not seconds >= 0:
        raise click.BadParameter(f"'{value}' is not a non-negative number of seconds (0 or 'none' for no limit)")
    return seconds


@cli.command(short_help="Validate many logs in parallel and write reports.",
             help="Validate many logs (files, folders, globs) in parallel and write reports.\n\n"
                  "    Each log is validated as by 'epslog validate' and the gates are checked on each; "
                  "one log that cannot be processed is reported as an error beside the others. A folder or a "
                  "glob leaves out the estimates epslog wrote (told by their content), and says so. "
                  "The report format follows the suffix of --report: .json (all results), .md (a summary "
                  "table for a merge request), .xml (JUnit: a test case per log, and one per gate of each log), "
                  ".html (a self-contained page with a plot per log of estimate against reference, each "
                  "named, and of the error). Every report names the reference each quantity was validated "
                  "against: ground truth or the testbed's.\n\n"
                  "    Exit code: that of the worst log (3 a log could not be processed, worse than 1 a gate "
                  "failed, worse than 0), at least 1 when a metric got worse than in --baseline by more than "
                  "--regression-tol; 2 usage error, 4 a report cannot be written (its folder missing or "
                  "read-only: refused before any log is read); 130 interrupted by SIGINT (Ctrl-C), 143 by "
                  "SIGTERM: the workers are stopped, and the reports are written together, every one or none.\n"
                  + _VALIDATE_HELP)  # fmt: skip
@click.argument("paths", nargs=-1, required=True)
@click.option("--report", "reports", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Report to write: .json, .md, .xml (JUnit) or .html (repeatable); '-': print it on stdout "
                   "(in --report-format), and each log's lines and the summary on stderr. Without one, the "
                   "lines, the summary and the exit code are all.")
@click.option("--report-format", type=click.Choice(("json", "md", "xml")), default=None,
              help="The format of the report printed for --report - [default: json].")
@click.option("-j", "--jobs", type=click.IntRange(min=1, max=limits.MAX_JOBS), default=None,
              help="Worker processes [default: the number of cores]. Each log runs in one, even with --jobs 1: "
                   "a log whose reader crashes the process or hangs is that log's error, and the batch goes on.")
@click.option("--log-timeout", metavar="SECONDS", default=None, callback=_log_timeout,
              help="The longest one log may take; its worker is then stopped and the log is an error [default: "
                   "60 s plus 10 s per MB of the file]. 0 or 'none' for no limit.")
@click.option("--baseline", type=click.Path(dir_okay=False, path_type=Path),
              help="An earlier JSON report (batch, or validate --json) to compare with.")
@click.option("--regression-tol", type=click.FloatRange(min=0), default=0.05, show_default=True,
              help="Relative worsening of a metric against --baseline that counts as a regression.")
@click.option("--compare", "compare_metrics", multiple=True, metavar="METRIC",
              help="Metric to compare with --baseline (repeatable) [default: rmse mae max_abs nrmse "
                   "nrmse_peak r2 pearson; convergence_s and in_band, which hang on where the error crosses the "
                   "band, and bias and lag_s only when asked]. What is compared is the metric, 1 - METRIC for r2, "
                   "pearson and in_band, |METRIC| for bias and lag_s.")
@method_option
@click.option("--cluster", metavar="ADDRESS", default=None,
              help="Run the logs as tasks on an existing Dask distributed cluster, e.g. tcp://scheduler:8786 "
                   "(needs pip install 'epslog[cluster]'; the workers must see the log files at the same "
                   "absolute paths and have epslog installed). --jobs is then ignored.")
@_validation_options
@log_read_options
@console_options
@reports_errors
def batch(paths, reports, report_format: str | None, jobs: int | None, log_timeout: float | None,
          baseline: Path | None, regression_tol: float, compare_metrics, cluster: str | None, settings, gates,
          params_path: Path | None, method: str, read) -> None:  # fmt: skip
    from .errors import Interrupted

    try:
        _batch(paths, _report_targets(reports, report_format), jobs, log_timeout, baseline, regression_tol,
               compare_metrics, cluster, settings, gates, params_path, method, read)  # fmt: skip
    except Interrupted as exc:  # stopped before the reports were renamed into place (they are all or none)
        exc.detail = exc.detail or "no report written"
        raise


def _report_targets(reports, report_format: str | None) -> list[tuple[Path, str]]:
    """``--report`` values as ``(path, suffix)``; ``-`` (at most one) takes ``--report-format``'s suffix."""
    stdout = [r for r in reports if str(r) == "-"]
    if len(stdout) > 1:
        raise click.BadParameter("'-' (standard output) can take one report only", param_hint="'--report'")
    if report_format is not None and not stdout:
        raise click.BadParameter("applies to '--report -' only (a file's format is its suffix)",
                                 param_hint="'--report-format'")  # fmt: skip
    return [(r, f".{report_format or 'json'}" if str(r) == "-" else r.suffix.lower()) for r in reports]


def _batch(paths, reports, jobs, log_timeout, baseline, regression_tol, compare_metrics, cluster, settings, gates,
           params_path, method, read) -> None:  # fmt: skip
    """The body of ``batch``."""
    from .batch.workers import start_server
    from .runtime.workers import can_fork

    if cluster is None and not can_fork():
        start_server()  # the workers' fork server loads epslog while this process does its own imports
    from .api import run_batch
    from .batch.reports import REPORT_SUFFIXES, write_reports
    from .batch.settings import DEFAULT_COMPARE, BatchSettings

    for report, suffix in reports:
        if suffix not in REPORT_SUFFIXES:
            raise click.BadParameter(f"{report}: unknown report format '{report.suffix}' "
                                     f"(use {', '.join(REPORT_SUFFIXES)})", param_hint="'--report'")  # fmt: skip
    from .io.inputs import BASELINE

    stdout = next((suffix for report, suffix in reports if str(report) == "-"), None)
    files = [report for report, _ in reports if str(report) != "-"]
    # a log named on its own (a folder's or a glob's have log suffixes, never a report's)
    _check_outputs(files, logs=[p for p in paths if Path(p).is_file()], params=params_path, read=read,
                   others=[(BASELINE, baseline)])  # fmt: skip
    try:
        batch_settings = BatchSettings(method=method, validation=settings, read=read, gates=gates, jobs=jobs,
                                       baseline=baseline, regression_tol=regression_tol,
                                       compare=tuple(compare_metrics) or DEFAULT_COMPARE, cluster=cluster,
                                       log_timeout=log_timeout)  # fmt: skip
    except EpslogError as exc:
        raise click.BadParameter(str(exc), param_hint="'--compare'" if "metric" in str(exc) else None) from None
    out = console()
    out.results_to_stderr = stdout is not None
    if out.progress_wanted():
        from .batch.logs import collect_logs

        found, unmatched = collect_logs(paths, skipped=[])
        out.progress = Progress(total=len(found) + len(unmatched), label="validating")
        out.progress.draw()

    def progress(outcome) -> None:  # each log's lines as it finishes: a job cut short shows how far it got
        if out.progress is not None:
            out.progress.done += 1  # drawn again below the log's lines
        _print_outcome(outcome)

    try:
        result = run_batch(paths, params=params_path, settings=batch_settings, progress=progress)
    finally:
        if out.progress is not None:
            out.progress.clear()
            out.progress = None
    if result.skipped:
        names = ", ".join(result.skipped[:5]) + (f" and {len(result.skipped) - 5} more" if len(result.skipped) > 5
                                                  else "")  # fmt: skip
        n = len(result.skipped)
        out.echo(f"skipped {n} file{'' if n == 1 else 's'} written by epslog (estimates, not logs): {names}")
    _print_regressions(result)
    write_reports(files, result, inputs=[baseline] if baseline else [])  # every one or none
    for report in files:
        out.echo(f"wrote {report}")
    out.echo(result.summary(), level=RESULT)
    if stdout is not None:
        from .batch.reports import render_report

        click.echo(render_report(result, stdout), nl=False)
    if result.exit_code:
        raise click.exceptions.Exit(result.exit_code)


def _print_outcome(o) -> None:
    """The lines of one log of a batch (click.echo flushes each)."""
    out = console()
    for w in o.warnings:
        out.echo(f"Warning: {w}", level=WARNING, style="warning")
    if o.status == "error":
        out.echo(f"ERROR {o.error if o.error.startswith(o.path) else f'{o.path}: {o.error}'}", level=RESULT,
                 style="error")  # fmt: skip
    else:
        passed = o.status == "passed"
        out.echo(f"{'pass ' if passed else 'FAIL '} {o.path}", level=RESULT, style="pass" if passed else "fail")
        for g in o.failed_gates:
            out.echo(f"      gate failed: {g.message}", level=RESULT)
    out.echo(f"{o.path}: {o.seconds:.2f} s", level=DETAIL)


def _print_regressions(result) -> None:
    """One line per log and quantity that regressed against the baseline, naming its metrics (with their values
    at -v), and the notes of the comparison (logs not in the baseline or gone from it)."""
    if result.baseline is not None:
        out = console()
        for note in result.baseline.notes:
            out.echo(f"baseline: {note}")
        for line in result.baseline.lines(detail=out.shows(DETAIL)):
            out.echo(f"REGRESSION {line}", level=RESULT, style="regression")


@cli.command(short_help="Describe LOG: its channels, units, rates, gaps, mapping.")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@log_read_options
@console_options
@reports_errors
def info(log: Path, as_json: bool, read) -> None:
    """Describe LOG: its channels (or topics and fields), units, rates, spans, gaps,
    and which canonical channels are found or missing (with --map, through the mapping);
    of each channel read, its rate, jitter and quantisation step; a warning, with the map
    entry to write, where values look like another unit than the one they are read in.
    """
    from .api import describe_file

    report = describe_file(log, read)
    console().echo(report.to_json() if as_json else report.to_text(), level=RESULT)


@cli.command(short_help="Choose the observer parameters: --bounds, --search or both.")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--bounds", "bounds", is_flag=True,
              help="Measure L1 (|dT_d/dt|) and L2 (|d omega_t/dt|) on the logs, the paper's way, and print the "
                   "gains (12) and (17) they give.")
@click.option("--search", "search_", is_flag=True,
              help="Search the free parameters (--vary) minimising nrmse(rack_force) + nrmse(driver_torque) "
                   "against the references, scored on held-out data too.")
@click.option("--margin", type=click.FloatRange(min=1.0, max=limits.MAX_MARGIN), default=1.5, show_default=True,
              help="--bounds: the bound used is the measured one times this.")
@click.option("--percentile", type=click.FloatRange(min=0, max=100, min_open=True), default=99.9,
              show_default=True, help="--bounds: percentile of the absolute derivative taken as the measured bound.")
@click.option("--vary", default=None, metavar="KEYS",
              help="--search: comma-separated keys of the method's parameter table to search [default: "
                   + _vary_defaults() + "].")
@click.option("--budget", type=click.IntRange(min=1), default=64, show_default=True,
              help="--search: most evaluations (each runs the observers over every log).")
@click.option("--time-limit", type=click.FloatRange(min=0, min_open=True), default=None,
              help="--search: stop after this many seconds.")
@click.option("--holdout", type=click.FloatRange(min=0, max=0.5), default=0.3, show_default=True,
              help="--search: share of each log held out from the search (one 2 s block in round(1/share)).")
@click.option("--holdout-log", "holdout_logs", multiple=True, type=click.Path(path_type=Path),
              help="--search: hold out this whole log instead (repeatable).")
@click.option("--skip", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Start-up transient left out of the objective [s].")
@click.option("--population", type=click.IntRange(min=1, max=limits.MAX_POPULATION), default=4, show_default=True,
              help="--search: candidates a round; with --seed, what decides the result.")
@click.option("-j", "--jobs", type=click.IntRange(min=1, max=limits.MAX_JOBS), default=None,
              help="--search: how many of a round's candidates run at once; changes the time, never the result "
                   "[default: the number of cores, at most --population].")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="--search: seed of the perturbations.")
@click.option("--below-bounds", is_flag=True,
              help="--bounds --search: let L1 and L2 go below the measured bounds (kept at or above them by default).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the tuned parameter file (.toml) here, for --params.")
@click.option("--force", is_flag=True,
              help="--search -o: write the tuned values even where they do worse on the held-out data than the "
                   "start (by default: not written, exit 1).")
@_hands_off_option()
@params_option
@method_option
@log_read_options
@console_options
@reports_errors
def tune(logs, bounds, search_, margin, percentile, vary, budget, time_limit, holdout, holdout_logs, skip,
         population, jobs, seed, below_bounds, output, force, hands_off, params_path, method, read) -> None:
    """Choose the observer parameters from LOGS: --bounds, --search, or both (the search then starts from
    the measured bounds times the margin, and keeps L1 and L2 at or above the measured ones)."""
    from .api import tune_files
    from .references.settings import BoundsSettings
    from .runtime.workers import default_jobs
    from .tune.settings import SearchSettings

    keys = None if vary is None else tuple(k.strip() for k in vary.split(",") if k.strip())
    bounds_settings = BoundsSettings(margin=margin, percentile=percentile) if bounds else None
    search_settings = SearchSettings(vary=keys, budget=budget, time_limit=time_limit, holdout=holdout, skip=skip,
                                     population=population, jobs=jobs or default_jobs(), seed=seed,
                                     below_bounds=below_bounds, force=force) if search_ else None  # fmt: skip
    out = console()
    progress = None
    if search_ and out.progress_wanted():
        out.progress = Progress(total=budget, label="tuning")

        def progress(done, best):
            out.progress.advance(done - out.progress.done)

    try:
        report = tune_files(logs, bounds=bounds_settings, search_settings=search_settings, params=params_path,
                            method=method, holdout_paths=holdout_logs, read=read, output=output,
                            progress=progress, sensors=_sensor_settings(hands_off))  # fmt: skip
    finally:
        if out.progress is not None:
            out.progress.clear()
            out.progress = None
    out.echo(report.format(), level=RESULT)
    if output is not None and report.held_out_worse and not force:  # the held-out check is the search's gate
        out.echo(f"Gate failed: the tuned values do worse on the held-out data than the start: {output} not "
                 "written (keep the start values)", level=RESULT, err=True, style="fail")  # fmt: skip
        raise click.exceptions.Exit(1)


@cli.command(short_help="Identify the testbed's plant parameters from its logs.")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Parameter file to write (TOML), for --params of every other command.")
@_hands_off_option("eq. (1a) gives J_s, d_s and the torque sensor's offset there")
@click.option("--fix", multiple=True, callback=_parse_with("fix"), metavar="KEY=VALUE",
              help="Hold a known plant value (a gear ratio from the drawing: r_m=18); repeatable.")
@click.option("--no-friction", is_flag=True, help="Do not fit the rack's Coulomb friction F_c in eq. (1b).")
@click.option("--bounds", "write_bounds", is_flag=True,
              help="Also write the observer bounds L1 and L2 measured on these logs into [observer] (by default "
                   "they are comments: they describe the manoeuvres, not the testbed; tune --bounds sets them "
                   "for a log).")
@click.option("--deriv-window", type=float, default=None, metavar="SECONDS",
              help="Savitzky-Golay window of every derivative and smoothed signal [default: 0.04].")
@click.option("--instruments/--least-squares", default=True, show_default=True,
              help="Fit eq. (13) by instrumental variables, its regressors lagged as instruments (k_s without the "
                   "low bias of noisy velocity sensors, at a larger variance), or by least squares as the other "
                   "equations (docs/identification.md).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Also write the result as JSON ('-' for standard output).")
@params_option
@log_read_options
@console_options
@reports_errors
def identify(logs, output, hands_off, fix, no_friction, write_bounds, deriv_window, instruments, json_path,
             params_path, read) -> None:
    """Fit the plant parameters that LOGS make identifiable, from the model's equations (13) (by
    instrumental variables), (1b) and (1a) (by least squares), and write them with the observer bounds
    and sensor noise levels measured on the same logs as a parameter file; what the logs cannot identify
    is kept from --params (or the preset), and the file says why beside each value (README: "Calibrating
    epslog to a testbed")."""
    from .api import identify_files
    from .identify.settings import IdentifySettings

    extra = {} if deriv_window is None else {"deriv_window": deriv_window}
    with _library_errors():
        settings = IdentifySettings(hands_off=hands_off, fix=dict(fix), friction=not no_friction,
                                    write_bounds=write_bounds, instruments=instruments, **extra)  # fmt: skip
    to_stdout = _text_stream(json_path)
    result = identify_files(logs, params=params_path, settings=settings, read=read, output=output,
                            json_path=None if to_stdout else json_path)  # fmt: skip
    out = console()
    for line in result.warnings:
        out.echo(f"Warning: {line}", level=WARNING, style="warning")
    out.echo(result.format(), level=RESULT, err=to_stdout)
    out.echo(f"{output}: parameters written")
    if to_stdout:
        from .files import json_text

        click.echo(json_text(result.to_dict()), nl=False)


def main() -> None:
    """Console-script entry point."""
    import os

    from .runtime.workers import QUIET_ENV

    # The system allocator returns freed Arrow buffers to the OS and keeps the
    # peak memory of a long log's run lower than pyarrow's default (mimalloc);
    # a pool the user chose is kept.
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    # rerun's compiled code logs its own warnings and errors to the terminal (a full disk: two coloured lines
    # of its file writer), beside the one line epslog prints of the same failure; RUST_LOG=warn shows them
    os.environ.setdefault("RUST_LOG", "off")
    for key, value in QUIET_ENV.items():  # no BLAS or jemalloc threads: batch can fork its workers
        os.environ.setdefault(key, value)
    from .errors import Interrupted
    from .runtime.interrupts import signals_raise

    with signals_raise():  # SIGINT and SIGTERM unwind the command as Interrupted: one line, 130 or 143
        try:
            cli(prog_name="epslog")  # click's standalone mode ends in SystemExit with the exit code
            code = 0
        except SystemExit as exc:
            code = exc.code
        except Interrupted as exc:  # a second signal meanwhile is ignored: the handler raises once
            click.echo(f"Error: {exc.message}", err=True)
            code = exc.exit_code
        _exit_now(code)


def _exit_now(code) -> None:
    """End the process with ``code`` without the interpreter's finalization.

    Every output is complete and closed by the time a command returns (they
    are written atomically); what finalization would still do is tear down
    numba's and pyarrow's machinery and collect every module's objects,
    a noticeable share of a run's wall time (the workers of
    ``epslog batch`` end this way already, as multiprocessing's children
    do).  So the standard streams are flushed and the
    process exits at once, with the code :class:`SystemExit` carried
    (``None`` is 0, a message is printed and gives 1, as in Python).  Under a
    profiler or a tracer (pyinstrument, cProfile, coverage), which report at
    exit, the process ends the normal way.
    """
    import os
    import sys

    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (epslog info | head): nothing more to say
            pass
    os._exit(code)
