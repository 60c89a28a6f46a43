"""``rov-cosim``: command line of the co-simulation master (also ``python -m cosim``).

Subcommands are registered in :data:`COMMANDS` with :func:`command`, all of this package's here
(``campaign`` lives in :mod:`cosim.campaign.cli`, imported when its parser is built: this module
imports the subcommands, never the reverse).  Other packages add theirs the same way, imported by
:func:`main` if listed in :data:`PLUGIN_MODULES` or through the ``rov_cosim.commands`` entry-point group::

    # mypackage/commands.py
    from cosim.cli import command

    @command("campaign", help="Monte Carlo fault campaign", description="...")
    def configure(p: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
        p.add_argument(...)
        return run_mine              # called with the parsed arguments; returns the exit code

Exit codes: 0 success, 1 the run stopped early (FMU error), 2 bad usage or an invalid scenario,
130 interrupted (Ctrl-C). Errors are one line on stderr, no traceback (``-vv`` shows it).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import signal
import sys
import threading
import time
import dataclasses
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

from . import __version__
from .errors import CosimError, FMUError, ScenarioError

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription

    from .scenario import Scenario

__all__ = ["main", "command", "COMMANDS", "Command", "PLUGIN_MODULES", "add_common_arguments", "setup_logging"]

PROG = "rov-cosim"
PLUGIN_MODULES: tuple[str, ...] = ()
EXIT_OK, EXIT_STOPPED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

Runner = Callable[[argparse.Namespace], int]
Configure = Callable[[argparse.ArgumentParser], Runner]


@dataclass
class Command:
    name: str
    help: str
    description: str
    configure: Configure


COMMANDS: dict[str, Command] = {}


def command(name: str, help: str, description: str = "") -> Callable[[Configure], Configure]:
    """Register a subcommand: the decorated function adds its arguments and returns its runner."""
    def deco(fn: Configure) -> Configure:
        COMMANDS[name] = Command(name, help, description or help, fn)
        return fn
    return deco


log = logging.getLogger("cosim")


def setup_logging(verbose: int, quiet: bool = False) -> None:
    level = logging.ERROR if quiet else [logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)]
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(h)
    root.setLevel(level)


def add_common_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more messages (-v: info, -vv: debug and tracebacks); FMU warnings and errors are "
                        "always shown")
    p.add_argument("-q", "--quiet", action="store_true", help="errors only, no progress bar")


def _fmu_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmus", metavar="DIR",
                   help="directory holding ROVPlant.fmu and ROVController.fmu (default: build/ of the working "
                        "directory, else of the source checkout, else the copies installed with the package)")
    p.add_argument("--plant", metavar="FMU", help="plant FMU (default: DIR/ROVPlant.fmu)")
    p.add_argument("--controller", metavar="FMU", help="controller FMU (default: DIR/ROVController.fmu)")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, not {text}")
    return v


class _Progress:
    """tqdm on stderr, only on a TTY and only once a run has lasted ~2 s (short runs stay quiet)."""

    DELAY = 2.0

    def __init__(self, enabled: bool, desc: str) -> None:
        self.bar = None
        self.enabled = enabled and sys.stderr.isatty()
        self.desc = desc
        self.t0: float | None = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            now = time.monotonic()
            if self.t0 is None:
                self.t0 = now
            if now - self.t0 < self.DELAY:
                return
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=done, desc=self.desc, unit="step", unit_scale=True,
                            file=sys.stderr, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def _sigint_deferred() -> Iterator[Callable[[], bool]]:
    """While the outputs are written, the first Ctrl-C only asks the writer to wrap up (it polls
    the returned callable); a second one raises KeyboardInterrupt as usual.

    A KeyboardInterrupt raised at a random point of the output phase could leave a CSV cut
    mid-row with no marker, or be swallowed as "Exception ignored in ..." when it lands in a
    finalizer of matplotlib's, and the run would exit 0: a flag cannot be lost. A SIGINT that is
    ignored (a background job of a non-interactive shell) stays ignored.
    """
    count = [0]
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None):
        yield lambda: False
        return

    def on_sigint(signum: int, frame: object) -> None:
        count[0] += 1
        if count[0] > 1:
            raise KeyboardInterrupt
        log.warning("interrupted: finishing the file being written (Ctrl-C again to stop at once)")

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield lambda: count[0] > 0
    finally:
        signal.signal(signal.SIGINT, old)


def _num(v: float | None, spec: str) -> str:
    """A summary figure; None is one that could not be computed (not finite, or an empty window)."""
    return "n/a" if v is None else format(v, spec)


# ---------------------------------------------------------------------- run
@command("run", help="run a scenario (default: the paper's Section V) and write CSV, summary, figures, report",
         description="Run a scenario on ROVPlant.fmu + ROVController.fmu and write results.csv, summary.json, "
                     "fig2..fig5 PNGs and report.md into --out.")
def _configure_run(p: argparse.ArgumentParser) -> Runner:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the shipped paper.toml)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: results/<scenario name>)")
    _fmu_arguments(p)
    p.add_argument("--ssp", metavar="FILE", help="take components, connections and parameter values from this "
                   "SSP archive instead of --fmus and the scenario's parameters")
    p.add_argument("--exchange", choices=("gauss-seidel", "jacobi"),
                   help="exchange scheme (default: the scenario's; gauss-seidel steps the controller first)")
    p.add_argument("--step", type=_positive, metavar="S", help="communication step in s (default: the scenario's, "
                   "else the controller FMU's DefaultExperiment stepSize)")
    p.add_argument("--stop", type=_positive, metavar="S", help="stop time in s (default: the scenario's)")
    p.add_argument("--record-every", type=int, metavar="K", help="keep every K-th communication point (default: "
                   "the scenario's record_every / record_interval, else all); long missions need it")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--no-validate", action="store_true", help="skip the checks before the run: fmpy's static "
                   "validation of the FMUs and the scenario's values against the FMUs (as `validate` does)")
    p.add_argument("--backend", default="auto", metavar="NAME",
                   help="stepping loop: auto (default: the compiled loop of cosim.fastloop where a C compiler "
                   "is there, else python), compiled, or python; all give bit-identical results")
    p.add_argument("--debug-logging", action="store_true",
                   help="switch the FMUs' own logging on (every FMI call; shown with -vv)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI generation of the FMUs: 2 (default: DIR/<Model>.fmu) or 3 (DIR/fmi3/<Model>.fmu)")
    return _run


def _run(a: argparse.Namespace) -> int:
    from .master import BACKENDS
    from .run import resolve_fmus, simulate, simulate_ssp_system, write_outputs
    from .scenario import load_scenario
    from .validate import check_against_fmus, check_fault_time

    sc = load_scenario(a.scenario)
    if a.record_every is not None:   # replaces the file's recording interval, whichever way it is given
        sc = dataclasses.replace(sc, record_interval=None)
    sc = _with_options(sc, exchange=a.exchange, step=a.step, stop=a.stop, record_every=a.record_every)
    note = check_fault_time(sc, stop_from_command_line=a.stop is not None)
    if note:  # --stop cut the run short of the fault on purpose (a quick look): said with -v
        log.info("--stop %g: %s", a.stop, note)
    if a.backend not in BACKENDS:
        try:
            importlib.import_module("cosim.fastloop")  # registers "compiled"
        except ImportError:
            pass
    if a.backend not in BACKENDS:
        raise ScenarioError(f"--backend must be one of {', '.join(sorted(BACKENDS))}, not {a.backend!r}")
    out = Path(a.out) if a.out else Path("results") / sc.name
    bar = _Progress(not a.quiet, sc.name)
    try:
        if a.ssp:
            result = simulate_ssp_system(a.ssp, sc, validate=not a.no_validate, progress=bar, backend=a.backend,
                                         logging_on=a.debug_logging)
        else:
            plant, controller = resolve_fmus(a.fmus, a.plant, a.controller, a.fmi)
            try:
                if not a.no_validate and a.fmi == 2:   # (the FMI 3.0 pair is the same model, checked as 2.0)
                    check_against_fmus(sc, plant, controller)   # the check `validate` makes: both agree
            except ScenarioError as exc:  # e.g. --stop 10.005 against the FMU's 10 ms step
                given = {k: v for k, v in (("step", a.step), ("stop", a.stop)) if v is not None}
                raise _option_error(exc, given, sc) from None
            result = simulate(sc, plant, controller, validate=not a.no_validate, progress=bar,
                              backend=a.backend, logging_on=a.debug_logging, fmi=a.fmi)
    finally:
        bar.close()
    with _sigint_deferred() as stop_requested:
        log.info("writing outputs to %s", out)
        outputs = write_outputs(result, sc, out, plots=not a.no_plots, stop_requested=stop_requested)
    s = outputs.summary_data
    if not result.completed:
        print(f"{PROG}: {result.stop_message()}; partial results written to {out}", file=sys.stderr)
        return EXIT_INTERRUPTED if result.interrupted or outputs.interrupted else EXIT_STOPPED
    if outputs.interrupted:
        o = s["outputs"]
        what = ("results.csv complete" if o["csv_complete"] else
                f"results.csv partial ({o['csv_rows']} of {len(result.time)} rows, marked by its last line)")
        print(f"{PROG}: interrupted while writing the outputs: {what}, {len(o['figures'])} of 4 figures; "
              f"summary.json and report.md written to {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if a.quiet:
        return EXIT_OK
    det, iso = s["detection"], s["isolation"]
    pre = s["errors_pre_fault"]
    lines = [f"{sc.name}: {s['stop_reason']} in {s['wall_time_s']:.2f} s wall ({s['us_per_step']:.2f} us/step), "
             f"step {s['step_s']:g} s, {s['exchange']}"]
    if det["time_s"] is not None:
        lines.append(f"  detected at {det['time_s']:.3f} s, isolated T{iso['thruster']} at "
                     f"{iso['time_s'] if iso['time_s'] is not None else float('nan'):.3f} s")
    else:
        lines.append("  no fault detected")
    for e in (pre, s.get("errors_recovered")):
        if e and any(e[k] is not None for k in ("x_m", "y_m", "phi_deg")):
            lines.append(f"  max error {e['window_s'][0]:g}-{e['window_s'][1]:g} s: x {_num(e['x_m'], '.2e')} m, "
                         f"y {_num(e['y_m'], '.2e')} m, phi {_num(e['phi_deg'], '.2e')} deg")
    lines.append(f"  peak thrust {_num(s['peak_thrust_N'], '.0f')} N; results in {out}/ (report.md)")
    print("\n".join(lines))
    return EXIT_OK


def _with_options(sc: Scenario, **options: Any) -> Scenario:
    """The scenario with --step/--stop/--exchange applied; a refused value is the option's error,
    not the scenario file's (which is fine)."""
    given = {k: v for k, v in options.items() if v is not None}
    try:
        return sc.with_overrides(**given)
    except ScenarioError as exc:
        raise _option_error(exc, given, sc) from None


def _option_error(exc: ScenarioError, given: dict[str, Any], sc: Scenario) -> ScenarioError:
    """An [experiment] error that --step/--stop caused, named after the options."""
    text = str(exc)
    if not given or "[experiment] " not in text:
        return exc
    opts = " ".join(f"--{k} {v:g}" if isinstance(v, float) else f"--{k} {v}" for k, v in given.items())
    head, what = text.split("[experiment] ", 1)   # head: "scenario FILE (where the step came from): "
    origin = head[head.find("(") + 1:head.rfind(")")] if "(" in head else ""
    note = f"; {origin}" if origin and origin != "command line" else ""
    return ScenarioError(f"{opts}: {what} (scenario {sc.source}{note})")


# ---------------------------------------------------------------------- validate
@command("validate", help="check a scenario file, the FMUs and an SSP archive without running",
         description="Validate a scenario (schema and values), the FMUs (fmpy.validation, loadable, interface "
                     "names of DESIGN section 4) and optionally an SSP archive. Exit 0 if all is well.")
def _configure_validate(p: argparse.ArgumentParser) -> Runner:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the shipped paper.toml)")
    _fmu_arguments(p)
    p.add_argument("--ssp", metavar="FILE", help="also read and check this SSP archive")
    p.add_argument("--no-fmus", action="store_true", help="only check the scenario (its number of steps only if it "
                   "gives a step: else the controller FMU's step is needed)")
    return _validate


def _validate(a: argparse.Namespace) -> int:
    from .fmu import FMUComponent
    from .run import check_overrides, resolve_fmus, with_step
    from .scenario import load_scenario
    from .system import CONTROLLER, PLANT, ROV_CONNECTIONS, has_port

    from .validate import check_against_fmus, check_fault_time

    sc = load_scenario(a.scenario)
    check_fault_time(sc)
    if a.no_fmus:
        print(f"scenario {sc.source}: ok (not checked against the FMUs)")
        return EXIT_OK
    pp, cp = resolve_fmus(a.fmus, a.plant, a.controller)
    with FMUComponent(pp, PLANT) as p, FMUComponent(cp, CONTROLLER) as c:
        comps = {PLANT: p, CONTROLLER: c}
        for conn in ROV_CONNECTIONS:
            for inst, var, want in ((conn.src, conn.src_var, "output"), (conn.dst, conn.dst_var, "input")):
                if not has_port(comps[inst], var, want):
                    raise FMUError(comps[inst].name, "interface check", detail=f"{var} must be an {want}")
        check_overrides(sc, comps)
        with_step(sc, c.default_step, f"the {c.name} FMU's DefaultExperiment")  # the horizon in the steps run takes
    # the values and the step against the FMUs' declared ranges and their own checks, as `run` does
    h = check_against_fmus(sc, pp, cp)
    print(f"scenario {sc.source}: ok (accepted by both FMUs at a step of {h:g} s)")
    print(f"{pp}: ok ({len(p.variable_names)} variables)")
    print(f"{cp}: ok ({len(c.variable_names)} variables, default step {c.default_step})")
    if a.ssp:
        from .ssp import read_ssp
        spec = read_ssp(a.ssp)
        print(f"{a.ssp}: ok ({len(spec.components)} components, {len(spec.connections)} connections)")
    return EXIT_OK


# ---------------------------------------------------------------------- pack-ssp
@command("pack-ssp", help="write rov_system.ssp (SSP 1.0: SystemStructure.ssd + both FMUs under resources/)",
         description="Pack both FMUs and the system (connections, parameter values of a scenario, step size) "
                     "into an SSP 1.0 archive that fmpy, libcosim and ecos can run.")
def _configure_pack(p: argparse.ArgumentParser) -> Runner:
    _fmu_arguments(p)
    p.add_argument("-o", "--output", metavar="FILE", default="build/rov_system.ssp",
                   help="archive to write (default: %(default)s)")
    p.add_argument("--scenario", metavar="FILE", help="scenario whose parameter values are bound (default: paper)")
    p.add_argument("--step", type=_positive, metavar="S", help="step size annotation (default: the scenario's, "
                   "else the controller's DefaultExperiment)")
    return _pack


def _pack(a: argparse.Namespace) -> int:
    from .run import resolve_fmus
    from .scenario import load_scenario
    from .ssp import pack_rov_ssp

    sc = load_scenario(a.scenario)
    pp, cp = resolve_fmus(a.fmus, a.plant, a.controller)
    path = pack_rov_ssp(pp, cp, a.output, sc, step=a.step)
    print(f"wrote {path}")
    return EXIT_OK


# ---------------------------------------------------------------------- engine
@command("engine", help="run an SSP archive in libcosim, ecos or fmpy's simulate_ssp (child process) -> CSV",
         description="Run an SSP archive in a third-party engine in a child process (a bad FMU takes those "
                     "engines' process down) and write the communication points as CSV.")
def _configure_engine(p: argparse.ArgumentParser) -> Runner:
    from .engines import ENGINES
    p.add_argument("engine", choices=sorted(ENGINES))
    p.add_argument("ssp", metavar="SSP", help="SSP archive, e.g. build/rov_system.ssp")
    p.add_argument("--stop", type=_positive, default=150.0, metavar="S", help="stop time in s (default: %(default)s)")
    p.add_argument("--step", type=_positive, metavar="S", help="step in s (default: the SSP's OSP annotation)")
    p.add_argument("-o", "--output", metavar="CSV", default="engine.csv", help="CSV to write (default: %(default)s)")
    return _engine


def _engine(a: argparse.Namespace) -> int:
    from .engines import DEFAULT_RECORD, run_engine
    from .scenario import MAX_STEPS

    step = a.step
    if step is None:
        from .ssp import read_ssp
        step = read_ssp(a.ssp).step_size  # None: the engine refuses it with its own message
    if step and not a.stop / step <= MAX_STEPS * (1 + 1e-9):
        # the drivers compute round(stop / step) (an OverflowError for --stop 1e308) and fmpy's
        # simulate_ssp would step for ever: the same limit as a scenario's horizon
        n = a.stop / step
        count = f"{n:.3g}" if math.isfinite(n) else "more than 1.8e+308"
        raise ScenarioError(f"--stop {a.stop:g} s needs {count} steps of {step:g} s"
                            f"{'' if a.step else ' (the SSP step annotation)'}; the limit is {MAX_STEPS}")
    cols = run_engine(a.engine, a.ssp, a.stop, a.step, DEFAULT_RECORD, csv_out=a.output)
    t_det = cols.get("controller.t_detect")
    iso = cols.get("controller.fault_thruster")
    fdi = ""
    if t_det is not None and iso is not None:
        # the controller's outputs: t_detect is -1 and fault_thruster 0 until they happen
        fdi = (f"; detected at {t_det[-1]:g} s" if t_det[-1] >= 0 else "; no fault detected")
        fdi += f", isolated T{int(iso[-1])}" if iso[-1] > 0 else (", nothing isolated" if t_det[-1] >= 0 else "")
    if not a.quiet:
        print(f"{a.engine}: {len(cols['time'])} steps to t={cols['time'][-1]:g} s -> {a.output}{fdi}")
    return EXIT_OK


# ---------------------------------------------------------------------- info
@command("info", help="show the interface of an FMU or the content of an SSP archive",
         description="Print the variables (name, causality, variability, type, start, unit) of FMUs, or the "
                     "components, connections and parameter values of an SSP archive.")
def _configure_info(p: argparse.ArgumentParser) -> Runner:
    p.add_argument("files", nargs="*", metavar="FILE", help="FMU or SSP files (default: both FMUs, found as "
                   "`run` finds them: build/, else the installed copies)")
    p.add_argument("--markdown", action="store_true", help="FMU variables as a Markdown table (for documentation)")
    return _info


def _info(a: argparse.Namespace) -> int:
    from .fmu import load_model_description
    from .locate import find_fmus
    files = a.files or [str(f) for f in find_fmus()]
    for f in files:
        if f.endswith(".ssp"):
            from .ssp import read_ssp
            spec = read_ssp(f)
            print(f"{f}: SSP, step {spec.step_size}")
            for c in spec.components:
                print(f"  component {c.name}: {c.source.name}, {len(c.parameters)} parameter values")
                for k, v in c.parameters.items():
                    print(f"      {k} = {v}")
            for conn in spec.connections:
                print(f"  {conn}")
            continue
        md = load_model_description(f, validate=False)
        if a.markdown:
            print(_markdown_table(md))
            continue
        de = md.defaultExperiment
        print(f"{f}: {md.modelName}, FMI {md.fmiVersion}, guid {md.guid}")
        if de:
            print(f"  default experiment: start {de.startTime}, stop {de.stopTime}, step {de.stepSize}")
        print(f"  {'name':18} {'causality':12} {'variability':12} {'type':8} {'start':>12} unit")
        for v in md.modelVariables:
            unit = v.unit or (v.declaredType.unit if v.declaredType is not None else "") or ""
            print(f"  {v.name:18} {v.causality:12} {v.variability:12} {v.type:8} {str(v.start or ''):>12} {unit}")
    return EXIT_OK


def _markdown_table(md: ModelDescription) -> str:
    rows = [f"**{md.modelName}** (FMI {md.fmiVersion} Co-Simulation, modelIdentifier `{md.coSimulation.modelIdentifier}`)", "",
            "| name | causality | variability | type | start | unit | description |", "|---|---|---|---|---|---|---|"]
    order = {"input": 0, "output": 1, "parameter": 2}
    for v in sorted(md.modelVariables, key=lambda v: order.get(v.causality, 3)):
        if v.causality not in order:
            continue
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else "") or ""
        desc = (v.description or "").replace("|", "\\|")
        rows.append(f"| `{v.name}` | {v.causality} | {v.variability} | {v.type} | {v.start if v.start is not None else ''} "
                    f"| {unit} | {desc} |")
    return "\n".join(rows) + "\n"


@command("campaign", help="run a Monte Carlo fault campaign and write FDI statistics",
         description="Run a Monte Carlo fault campaign (TOML file with a seed) over "
                     "ROVPlant.fmu + ROVController.fmu; append one row per run to "
                     "DIR/runs.jsonl and write summary.json, summary.md and plots.")
def _configure_campaign(p: argparse.ArgumentParser) -> Runner:
    from .campaign import cli as campaign_cli
    p.epilog = campaign_cli.EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    campaign_cli.add_arguments(p)
    return campaign_cli.command


# ---------------------------------------------------------------------- main
def _load_plugins() -> None:
    for mod in PLUGIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    try:
        eps = metadata.entry_points(group="rov_cosim.commands")
    except Exception:  # pragma: no cover
        eps = []
    for ep in eps:
        ep.load()


_DESCRIPTION = f"""\
Co-simulation master for the fault-tolerant ROV FMUs (ROVPlant.fmu, ROVController.fmu), built on FMPy.

Run the paper's scenario (Section V) and write CSV, summary, Figs 2-5 and a report:

    {PROG} run --out results/paper

Show the interface of an FMU, check a scenario and the FMUs:

    {PROG} info build/ROVController.fmu
    {PROG} validate --scenario my.toml

Pack the system as SSP 1.0 and run it in libcosim:

    {PROG} pack-ssp -o build/rov_system.ssp
    {PROG} engine libcosim build/rov_system.ssp -o libcosim.csv
"""


def build_parser() -> argparse.ArgumentParser:
    _load_plugins()
    parser = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter, description=_DESCRIPTION,
        epilog=f"Run '{PROG} <command> --help' for the options of a command.\n\n"
               "Exit codes: 0 done, 1 the run stopped early (FMU error), every run of a campaign failed, or a\n"
               "file is bad, 2 bad usage or an invalid scenario (also one the FMUs refuse), 130 interrupted\n"
               "(Ctrl-C; what was recorded is written).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for cmd in COMMANDS.values():
        sp = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description)
        runner = cmd.configure(sp)
        if not any(a.dest == "verbose" for a in sp._actions):
            add_common_arguments(sp)
        sp.set_defaults(_runner=runner)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    if not getattr(a, "_runner", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    setup_logging(a.verbose, a.quiet)
    try:
        return int(a._runner(a) or 0)
    except ScenarioError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (CosimError, OSError) as exc:  # OSError: an output that cannot be written, a file that cannot be read
        if a.verbose >= 2:
            log.exception("details")
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_STOPPED
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
