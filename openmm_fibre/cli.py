"""The ``openmm-fibre`` command: how a person drives the package.

Refused input (any :class:`~openmm_fibre.errors.InputError`: a bad scenario, particle or field
file, parameter, time step or output path) prints one line ``openmm-fibre: error: ...`` and
exits with code 2; a run that blows up prints its message and exits with code 3, keeping every
frame written before. Anything else is a bug in the package and shows its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import logging
import sys
import textwrap
from pathlib import Path

from openmm_fibre import __version__
from openmm_fibre.errors import InputError, SimulationBlowUp

EXIT_USAGE = 2
EXIT_BLOWUP = 3

DESCRIPTION = """\
Simulate particles built from spherical subunits (rods, plates, balls, chains, spaceframes
joined by elastic bonds) in viscous flow, on OpenMM, after C. G. Joung's 2003 thesis. All
quantities are non-dimensional: subunit radius 1, time in strain.

example:
  openmm-fibre run systems/quickstart.toml --output runs/quickstart
  openmm-fibre plot runs/quickstart
  openmm-fibre sweep systems/sweeps/sweep_example.toml --output runs/sweep

Bad input exits with code 2 and one line naming the problem, a run that blows up with code 3
(frames written so far are kept); -v shows the choices made automatically."""



class _Refused(InputError):
    """A command-line argument refused by the CLI itself."""


def _fail(msg, code=EXIT_USAGE):
    print(f"openmm-fibre: error: {msg}", file=sys.stderr)
    return code


def _os_error(what: str, e: OSError) -> InputError:
    """An OS error on a path the user gave, as one line (the errno text, without ``[Errno n]``)."""
    where = f"{e.filename}: " if e.filename else ""
    return _Refused(f"{what}: {where}{e.strerror or e}")


def _output_file(path, what: str) -> Path:
    """A file the user asked us to write: refuse a folder (or a missing folder) before any work."""
    p = Path(path)
    if p.is_dir():
        raise _Refused(f"{what}: --output {p} is a directory; give a file name (e.g. {p / ('out' + p.suffix)})"
                       if p.suffix else f"{what}: --output {p} is a directory; give a file name inside it")
    if not p.parent.is_dir():
        raise _Refused(f"{what}: --output {p}: folder {p.parent} does not exist")
    return p


# -- commands ----------------------------------------------------------------------------------
def _cmd_run(args):
    from openmm_fibre.runner import run_scenario
    from openmm_fibre.scenario import load_scenario

    if args.resume and args.overwrite:
        raise _Refused("run: --resume and --overwrite exclude each other (--resume continues the run in the "
                       "folder, --overwrite replaces it)")
    scenario = load_scenario(args.config)
    try:
        res = run_scenario(scenario, args.output, engine=args.engine, platform=args.platform,
                           integrator=args.integrator, resume=args.resume,
                           overwrite=args.overwrite, progress=not args.quiet)
    except SimulationBlowUp as e:
        print(f"openmm-fibre: error: {e}; frames written so far are kept in {args.output}", file=sys.stderr)
        return EXIT_BLOWUP
    except OSError as e:
        if e.filename is None:  # not about a path the user gave: a bug, shown as one
            raise
        raise _os_error(f"run: --output {args.output}", e) from None
    if res.ended:
        print(f"run ended early: {res.ended}")
    print(f"wrote {res.frames} frames to strain {res.strain:.6g} in {res.output} "
          f"({res.engine}/{res.platform}{', ' + res.integrator + ' integrator' if res.integrator else ''}, "
          f"{res.steps_per_second:.3g} steps/s)")
    return 0


def _cmd_sweep(args):
    from openmm_fibre.sweep import load_grid, run_sweep

    grid = load_grid(args.grid)
    try:
        res = run_sweep(grid, args.output, scheduler=args.scheduler, workers=args.workers, engine=args.engine,
                        platform=args.platform, progress=not args.quiet, timeout=args.connect_timeout)
    except OSError as e:
        if e.filename is None:
            raise
        raise _os_error(f"sweep: --output {args.output}", e) from None
    print(f"{res.finished} of {res.points} points finished ({res.ran} run now, {res.points - res.ran} "
          f"found finished); wrote {res.table}" + (f" and {res.plot}" if res.plot else ""))
    if res.blew_up:
        print(f"openmm-fibre: error: {res.blew_up} point(s) blew up (status in {res.table}; their frames are kept)",
              file=sys.stderr)
        return EXIT_BLOWUP
    return 0


def _keyword_options(fn):
    """Keyword-only parameters of ``fn``: [(name, type, default)] (without an annotated type, the
    default's type, else float)."""
    from openmm_fibre.scenario.models import keyword_parameters

    return [(k, ann or (type(d) if isinstance(d, (bool, int, float, str)) else float), d)
            for k, ann, d in keyword_parameters(fn)]


def _geometry_options(fn):
    """Keyword-only parameters of a geometry function: name -> (type, default)."""
    return {k: (t, d) for k, t, d in _keyword_options(fn)}


def _cmd_flow(args, extra):
    from openmm_fibre.flows.fieldio import read_field, write_field

    if args.action == "check":
        if extra:
            raise _Refused(f"flow check: unexpected arguments {' '.join(extra)}")
        if Path(args.target).is_dir():
            raise _Refused(f"flow check: {args.target} is a directory, not a field file")
        f = read_field(args.target)
        (x0, y0), (x1, y1) = f.bounds
        speed = (f.velocity**2).sum(axis=1).max() ** 0.5
        print(f"{args.target}: {f.name}, {len(f.points)} nodes, {len(f.cells)} {'6-node' if f.order == 2 else '3-node'} "
              f"triangles, x {x0:.6g}..{x1:.6g}, y {y0:.6g}..{y1:.6g}, max speed {speed:.6g}, "
              f"reference rate {f.reference_rate:.6g} ({f.reference})"
              + (f", periodic in x over {f.periodic_x}" if f.periodic_x else ""))
        return 0
    from openmm_fibre.flows.stokes import GEOMETRIES

    if args.target not in GEOMETRIES:
        raise _Refused(f"unknown geometry {args.target!r} (geometries: {', '.join(sorted(GEOMETRIES))})")
    if not args.output:
        raise _Refused("flow solve: --output FIELD.vtu is required")
    fn = GEOMETRIES[args.target]
    opts = _geometry_options(fn)
    what = f"flow solve {args.target}"
    kwargs = {}
    for key, val in _option_pairs(what, extra):
        flag = "--" + key.replace("_", "-")
        if key not in opts:
            raise _Refused(f"{what}: unknown option {flag} (options: "
                           f"{', '.join('--' + k.replace('_', '-') for k in opts)})")
        t = opts[key][0]
        if t is bool:
            if val.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise _Refused(f"{what}: {flag} must be true or false, got {val!r}")
            kwargs[key] = val.lower() in ("true", "1", "yes")
        else:
            try:
                kwargs[key] = t(val)
            except ValueError:
                raise _Refused(f"{what}: {flag} must be {t.__name__}, got {val!r}") from None
    out = _output_file(args.output, what)
    try:
        f = fn(**kwargs)
    except InputError as e:  # a geometry's own range check: name the command
        raise _Refused(f"{what}: {e}") from None
    try:
        write_field(f, out)
    except OSError as e:
        raise _os_error(f"{what}: cannot write --output", e) from None
    print(f"wrote {args.target} field ({len(f.points)} nodes, {len(f.cells)} triangles) to {out}")
    return 0


def _cmd_plot(args):
    from openmm_fibre.io.plots import plot_run

    folder = Path(args.folder)
    p = folder / "observables.h5"
    if not p.is_file():
        raise _Refused(f"{folder}: no observables.h5 (is this a run folder?)")
    try:
        for path in plot_run(folder):
            print(f"wrote {path}")
    except OSError as e:
        raise _Refused(f"{p}: cannot plot: {e}") from None
    return 0


def _cmd_capabilities(args):
    from openmm_fibre.capabilities import markdown_table

    print(markdown_table())
    return 0


def _cmd_schema(args):
    import json

    from openmm_fibre.scenario.models import scenario_schema

    text = json.dumps(scenario_schema(), indent=2) + "\n"
    if args.output is None:
        sys.stdout.write(text)
        return 0
    out = _output_file(args.output, "schema")
    try:
        out.write_text(text)
    except OSError as e:
        raise _os_error("schema: cannot write --output", e) from None
    print(f"wrote the scenario schema to {out} (the README says how to point an editor at it)")
    return 0


def _option_pairs(what, tokens):
    """(key, value text) for each ``--key value`` or ``--key=value`` in tokens (dashes in keys
    read as underscores); a stray word or a missing value is refused naming ``what``."""
    it = iter(tokens)
    for tok in it:
        if not tok.startswith("--"):
            raise _Refused(f"{what}: unexpected argument {tok!r} (options are --key value)")
        key = tok[2:].replace("-", "_")
        if "=" in key:
            key, val = key.split("=", 1)
        else:
            val = next(it, None)
            if val is None:
                raise _Refused(f"{what}: option --{key.replace('_', '-')} needs a value")
        yield key, val


def _parse_builder_options(name, tokens):
    """``--key value`` pairs (values parsed as TOML scalars) -> builder keyword arguments."""
    import tomllib

    from openmm_fibre.scenario import ScenarioError, builder_kwargs

    raw = {}
    for key, val in _option_pairs(f"species {name}", tokens):
        try:
            raw[key] = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            raw[key] = val  # a bare word: a string
    return builder_kwargs(name, raw, lambda k, m: ScenarioError(f"species {name}: --{k}: {m}"))


def _cmd_species(args, extra):
    from openmm_fibre.particles.builders import BUILDERS
    from openmm_fibre.particles.primitive import write_primitive

    if args.name not in BUILDERS:
        raise _Refused(f"unknown species {args.name!r} (builders: {', '.join(sorted(BUILDERS))})")
    kwargs = _parse_builder_options(args.name, extra)
    out = _output_file(args.output, f"species {args.name}")
    sp = BUILDERS[args.name](**kwargs)
    try:
        write_primitive(sp, out)
    except OSError as e:
        raise _os_error(f"species {args.name}: cannot write --output", e) from None
    print(f"wrote {sp.n_subunits} subunits and {len(sp.bonds)} bonds of {args.name} to {out}")
    return 0


# -- help --------------------------------------------------------------------------------------
def _first_line(fn) -> str:
    import inspect

    return (inspect.getdoc(fn) or "").split("\n")[0]


def _options_help(fn) -> list[str]:
    from openmm_fibre.scenario.models import param_docs

    docs = param_docs(fn)
    lines = []
    for k, t, d in _keyword_options(fn):
        name = "--" + k.replace("_", "-")
        head = f"    {name} {t.__name__.upper()}" + ("" if d is None else f" (default {d!r})")
        doc = docs.get(k, "")
        lines.append(head)
        if doc:
            lines += textwrap.wrap(doc, 96, initial_indent=" " * 8, subsequent_indent=" " * 8)
    return lines


def _species_epilog() -> str:
    from openmm_fibre.particles.builders import BUILDERS

    lines = ["builders and their options (in a scenario's [[particles]] table the same keys, with underscores):"]
    for name, fn in BUILDERS.items():
        lines += ["", f"  {name}: {_first_line(fn)}", *_options_help(fn)]
    lines += ["", "example:", "  openmm-fibre species square_rod --levels 20 --E 8000 --output rod.prim"]
    return "\n".join(lines)


def _flow_epilog() -> str:
    from openmm_fibre.flows.stokes import GEOMETRIES

    lines = ["geometries and their options (--option value; in a scenario: [flow] geometry = NAME with",
             "the same names, underscores for dashes, in [flow.geometry_options]):"]
    for name, fn in GEOMETRIES.items():
        lines += ["", f"  {name}: {_first_line(fn)}", *_options_help(fn)]
    lines += ["", "examples:", "  openmm-fibre flow solve couette --n-radial 24 --r-outer 3.717 --output couette.vtu",
              "  openmm-fibre flow check couette.vtu"]
    return "\n".join(lines)


class _DetailedHelp(argparse.Action):
    """``-h``: the subcommand's help with a long epilog made only when asked for (it reads every
    builder's or geometry's signature and docstring, which costs imports)."""

    def __init__(self, option_strings, dest, epilog=None, **kw):
        self.make_epilog = epilog
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="show this help and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        parser.epilog = self.make_epilog()
        parser.print_help()
        parser.exit()


# -- parser and main ---------------------------------------------------------------------------
def build_parser():
    raw = argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(prog="openmm-fibre", description=DESCRIPTION, formatter_class=raw)
    ap.add_argument("--version", action="version", version=f"openmm-fibre {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="show the package's INFO messages on stderr")
    verbose = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a subcommand's own default must not overwrite a -v given before the command
    verbose.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                         help="show the package's INFO messages (automatic choices) on stderr")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", title="commands")
    r = sub.add_parser("run", parents=[verbose], help="run a scenario (TOML) into an output folder",
                       description="Run a scenario file into an output folder (topology.pdb, trajectory.dcd, "
                                   "observables.h5, checkpoint.npz, scenario.toml).")
    r.add_argument("config", help="scenario file (.toml); see systems/ and `openmm-fibre schema`")
    r.add_argument("--output", "-o", required=True, help="output folder")
    r.add_argument("--engine", choices=("openmm", "reference"), help="override the scenario's engine")
    r.add_argument("--platform", choices=("auto", "Reference", "CPU", "OpenCL", "CUDA"),
                   help="OpenMM platform (auto: the fastest for the forces present)")
    r.add_argument("--integrator", choices=("auto", "compiled", "custom"),
                   help="OpenMM integrator: compiled (the plugin's), custom (CustomIntegrators), "
                        "auto (compiled where it runs); overrides [engine] integrator")
    r.add_argument("--resume", action="store_true", help="continue from the folder's last checkpoint")
    r.add_argument("--overwrite", action="store_true", help="replace a run already in the folder")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    w = sub.add_parser("sweep", parents=[verbose], formatter_class=raw,
                       help="run a scenario over a grid of its keys, the points as Dask tasks",
                       description="Run a scenario over the Cartesian product of the values of some of its keys "
                                   "(a grid file), each point an independent\ntask on Dask: a local cluster of one "
                                   "process per core, or the scheduler given by --scheduler. Writes\n"
                                   "DIR/points/NNNN_KEY=VALUE.../ (a run folder and result.json each), "
                                   "DIR/results.csv and DIR/sweep.png.\nA rerun skips finished points and resumes "
                                   "interrupted ones. Needs the sweep extra: pip install 'openmm-fibre[sweep]'.",
                       epilog=textwrap.dedent("""\
                           grid file:
                             scenario = "../quickstart.toml"      # relative to the grid; or an inline [scenario] table
                             plot = "orbit_constant"              # optional: the column sweep.png draws
                             [axes]                               # dotted scenario keys; first axis slowest
                             "particles.E" = [2000.0, 8000.0]     # [[particles]] table N: "particles.N.E"
                             "integrator.strain" = [35.0, 70.0]

                           example:
                             openmm-fibre sweep systems/sweeps/sweep_example.toml --output runs/sweep
                             openmm-fibre sweep grid.toml --output runs/grid --scheduler tcp://127.0.0.1:8786"""))
    w.add_argument("grid", help="grid file (.toml)")
    w.add_argument("--output", "-o", required=True, help="sweep folder (points/, results.csv, sweep.png)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, tcp://HOST:PORT (e.g. a dask-jobqueue cluster's scheduler_address)")
    w.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster (default: one per core)")
    w.add_argument("--connect-timeout", type=float, default=5.0, metavar="SECONDS",
                   help="how long to wait for --scheduler to answer (default 5)")
    w.add_argument("--engine", choices=("openmm", "reference"), help="override every point's engine")
    w.add_argument("--platform", choices=("auto", "Reference", "CPU", "OpenCL", "CUDA"),
                   help="override every point's OpenMM platform")
    w.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p = sub.add_parser("plot", parents=[verbose], help="plot a run folder's observables",
                       description="Write orientation.png, orbit.png and orbit_constant.png into a run folder.")
    p.add_argument("folder", help="a run's output folder")
    s = sub.add_parser("species", parents=[verbose], add_help=False, formatter_class=raw,
                       help="write a builder's particle as a primitive-matrix file",
                       description="Write a built particle as a primitive-matrix file. Builder options are "
                                   "given as --key value (values read as TOML: 40, 8000.0, true, straight).")
    s.add_argument("-h", "--help", action=_DetailedHelp, epilog=_species_epilog)
    s.add_argument("name", help="builder name (listed below)")
    s.add_argument("--output", "-o", required=True, help="primitive-matrix file to write")
    f = sub.add_parser("flow", parents=[verbose], add_help=False, formatter_class=raw,
                       help="solve a 2D flow field (couette, channel, diverging, y4) or check a field file",
                       description="flow solve GEOMETRY --output FIELD.vtu [--option value ...]: solve a shipped "
                                   "geometry and write the field;\nflow check FIELD.vtu: read a field file and "
                                   "summarise it.")
    f.add_argument("-h", "--help", action=_DetailedHelp, epilog=_flow_epilog)
    f.add_argument("action", choices=("solve", "check"))
    f.add_argument("target", help="geometry name (solve) or field file (check)")
    f.add_argument("--output", "-o", help="field file to write (.vtu)")
    c = sub.add_parser("schema", parents=[verbose], help="write the JSON schema of scenario files",
                       description="Write the JSON schema of the scenario format. Editors with a TOML language "
                                   "server (VS Code's Even Better TOML, anything on taplo) then complete and check "
                                   "scenario files: put `#:schema PATH` as a scenario's first line, or map "
                                   "files to it in .taplo.toml (see the README).")
    c.add_argument("--output", "-o", help="file to write (default: standard output)")
    sub.add_parser("capabilities", parents=[verbose], help="print what runs with what (the capability table)",
                   description="Print the combinations of engine, platform, scheme, flow, cell and interactions "
                               "that are not offered, with the reason and the scenario key to change "
                               "(openmm_fibre/capabilities.py; the README shows the same table).")
    return ap


def _log_to_stderr(verbose: bool) -> logging.Handler:
    """Show the package's messages on stderr for one command: INFO and up with -v, else warnings."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("openmm-fibre: %(levelname)s: %(message)s"))
    handler.setLevel(logging.INFO if verbose else logging.WARNING)
    pkg = logging.getLogger("openmm_fibre")
    pkg.addHandler(handler)
    if verbose and pkg.getEffectiveLevel() > logging.INFO:
        pkg.setLevel(logging.INFO)
    return handler


def main(argv=None):
    """Run the command line ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Refused input returns 2 after one ``openmm-fibre: error:`` line, a blown-up run 3; any other
    exception propagates (a bug: its traceback is the useful report).
    """
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args, extra = ap.parse_known_args(argv)
    if extra and args.command not in ("species", "flow"):
        ap.error(f"unrecognized arguments: {' '.join(extra)}")
    commands = {"run": _cmd_run, "sweep": _cmd_sweep, "plot": _cmd_plot, "schema": _cmd_schema, "capabilities": _cmd_capabilities,
                "species": lambda a: _cmd_species(a, extra), "flow": lambda a: _cmd_flow(a, extra)}
    pkg = logging.getLogger("openmm_fibre")
    level = pkg.level
    handler = _log_to_stderr(getattr(args, "verbose", False))
    try:
        return commands[args.command](args)
    except SimulationBlowUp as e:
        return _fail(str(e), EXIT_BLOWUP)
    except InputError as e:
        return _fail(" ".join(str(e).split("\n")))
    finally:  # main() may be called again in one process (tests, scripts): leave logging as found
        pkg.removeHandler(handler)
        pkg.setLevel(level)


if __name__ == "__main__":
    sys.exit(main())
