"""How a person drives it: ``openmm-fibre run | plot | species | flow``.

User errors (a bad scenario, particle file, parameter or time step) print one line
``openmm-fibre: error: ...`` and exit with code 2; a run that blows up prints its message and
exits with code 3, keeping every frame written before. Anything else is a bug and shows its
traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_USAGE = 2
EXIT_BLOWUP = 3


def _fail(msg, code=EXIT_USAGE):
    print(f"openmm-fibre: error: {msg}", file=sys.stderr)
    return code


def _cmd_run(args):
    from openmm_fibre.runner import RunError, SimulationBlowUp, run_scenario
    from openmm_fibre.scenario import load_scenario

    try:
        scenario = load_scenario(args.config)
        res = run_scenario(scenario, args.output, engine=args.engine, platform=args.platform, resume=args.resume,
                           overwrite=args.overwrite, progress=not args.quiet)
    except SimulationBlowUp as e:
        return _fail(f"{e}; frames written so far are kept in {args.output}", EXIT_BLOWUP)
    except (ValueError, RunError, OSError) as e:
        return _fail(str(e))
    if res.ended:
        print(f"run ended early: {res.ended}")
    print(f"wrote {res.frames} frames to strain {res.strain:.6g} in {res.output} "
          f"({res.engine}/{res.platform}, {res.steps_per_second:.3g} steps/s)")
    return 0


def _geometry_options(fn):
    """Keyword-only parameters of a geometry function: name -> (type, default)."""
    import inspect

    out = {}
    for k, p in inspect.signature(fn).parameters.items():
        if p.kind is p.KEYWORD_ONLY:
            t = type(p.default) if p.default is not None and p.default is not inspect.Parameter.empty else float
            out[k] = (t, p.default)
    return out


def _cmd_flow(args, extra):
    from openmm_fibre.flows.field import FieldError
    from openmm_fibre.flows.fieldio import read_field, write_field

    if args.action == "check":
        if extra:
            return _fail(f"flow check: unexpected arguments {' '.join(extra)}")
        try:
            f = read_field(args.target)
        except FieldError as e:
            return _fail(str(e))
        (x0, y0), (x1, y1) = f.bounds
        speed = (f.velocity**2).sum(axis=1).max() ** 0.5
        print(f"{args.target}: {f.name}, {len(f.points)} nodes, {len(f.cells)} {'6-node' if f.order == 2 else '3-node'} "
              f"triangles, x {x0:.6g}..{x1:.6g}, y {y0:.6g}..{y1:.6g}, max speed {speed:.6g}, "
              f"reference rate {f.reference_rate:.6g} ({f.reference})"
              + (f", periodic in x over {f.periodic_x}" if f.periodic_x else ""))
        return 0
    from openmm_fibre.flows.stokes import GEOMETRIES

    if args.target not in GEOMETRIES:
        return _fail(f"unknown geometry {args.target!r} (geometries: {', '.join(sorted(GEOMETRIES))})")
    if not args.output:
        return _fail("flow solve: --output FIELD.vtu is required")
    fn = GEOMETRIES[args.target]
    opts = _geometry_options(fn)
    what = f"flow solve {args.target}"
    kwargs = {}
    try:
        for key, val in _option_pairs(what, extra):
            flag = "--" + key.replace("_", "-")
            if key not in opts:
                raise ValueError(f"{what}: unknown option {flag} (options: "
                                 f"{', '.join('--' + k.replace('_', '-') for k in opts)})")
            t = opts[key][0]
            if t is bool:
                if val.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(f"{what}: {flag} must be true or false, got {val!r}")
                kwargs[key] = val.lower() in ("true", "1", "yes")
            else:
                try:
                    kwargs[key] = t(val)
                except ValueError:
                    raise ValueError(f"{what}: {flag} must be {t.__name__}, got {val!r}") from None
    except ValueError as e:
        return _fail(str(e))
    try:
        f = fn(**kwargs)
        write_field(f, args.output)
    except (ValueError, OSError) as e:
        return _fail(f"flow solve {args.target}: {e}")
    print(f"wrote {args.target} field ({len(f.points)} nodes, {len(f.cells)} triangles) to {args.output}")
    return 0


def _cmd_plot(args):
    from openmm_fibre.io.plots import plot_run

    p = Path(args.folder) / "observables.h5"
    if not p.is_file():
        return _fail(f"{args.folder}: no observables.h5 (is this a run folder?)")
    try:
        for path in plot_run(args.folder):
            print(f"wrote {path}")
    except (OSError, KeyError, ValueError) as e:
        return _fail(f"{p}: cannot plot: {e}")
    return 0


def _option_pairs(what, tokens):
    """(key, value text) for each ``--key value`` or ``--key=value`` in tokens (dashes in keys
    read as underscores); a stray word or a missing value is a ValueError naming ``what``."""
    it = iter(tokens)
    for tok in it:
        if not tok.startswith("--"):
            raise ValueError(f"{what}: unexpected argument {tok!r} (options are --key value)")
        key = tok[2:].replace("-", "_")
        if "=" in key:
            key, val = key.split("=", 1)
        else:
            val = next(it, None)
            if val is None:
                raise ValueError(f"{what}: option --{key.replace('_', '-')} needs a value")
        yield key, val


def _parse_builder_options(name, tokens):
    """``--key value`` pairs (values parsed as TOML scalars) -> builder keyword arguments."""
    import tomllib

    from openmm_fibre.scenario import ScenarioError, builder_kwargs

    raw = {}
    try:
        pairs = list(_option_pairs(f"species {name}", tokens))
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    for key, val in pairs:
        try:
            raw[key] = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            raw[key] = val  # a bare word: a string
    return builder_kwargs(name, raw, lambda k, m: ScenarioError(f"species {name}: --{k}: {m}"))


def _cmd_species(args, extra):
    from openmm_fibre.particles.builders import BUILDERS
    from openmm_fibre.particles.primitive import write_primitive

    if args.name not in BUILDERS:
        return _fail(f"unknown species {args.name!r} (builders: {', '.join(sorted(BUILDERS))})")
    try:
        kwargs = _parse_builder_options(args.name, extra)
        sp = BUILDERS[args.name](**kwargs)
        write_primitive(sp, args.output)
    except (ValueError, OSError) as e:
        return _fail(str(e))
    print(f"wrote {sp.n_subunits} subunits and {len(sp.bonds)} bonds of {args.name} to {args.output}")
    return 0


def build_parser():
    ap = argparse.ArgumentParser(prog="openmm-fibre", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario (TOML) into an output folder")
    r.add_argument("config", help="scenario file (.toml)")
    r.add_argument("--output", "-o", required=True, help="output folder")
    r.add_argument("--engine", choices=("openmm", "reference"), help="override the scenario's engine")
    r.add_argument("--platform", choices=("auto", "Reference", "CPU", "OpenCL", "CUDA"),
                   help="OpenMM platform (auto: the fastest for the forces present)")
    r.add_argument("--resume", action="store_true", help="continue from the folder's last checkpoint")
    r.add_argument("--overwrite", action="store_true", help="replace a run already in the folder")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p = sub.add_parser("plot", help="plot a run folder's observables")
    p.add_argument("folder")
    s = sub.add_parser("species", help="write a builder's particle as a primitive-matrix file",
                       description="Builder options are given as --key value (e.g. --levels 40 --E 8000).")
    s.add_argument("name", help="builder name")
    s.add_argument("--output", "-o", required=True, help="primitive-matrix file to write")
    f = sub.add_parser("flow", help="solve a 2D flow field (couette, channel, diverging, y4) or check a field file",
                       description="flow solve GEOMETRY --output FIELD.vtu [--option value ...]; "
                                   "flow check FIELD.vtu. Geometry options are the keyword arguments of the "
                                   "functions in openmm_fibre.flows.stokes (e.g. --n-radial 24 --r-outer 3.717).")
    f.add_argument("action", choices=("solve", "check"))
    f.add_argument("target", help="geometry name (solve) or field file (check)")
    f.add_argument("--output", "-o", help="field file to write (.vtu)")
    return ap


def main(argv=None):
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args, extra = ap.parse_known_args(argv)
    if args.command == "species":
        return _cmd_species(args, extra)
    if args.command == "flow":
        return _cmd_flow(args, extra)
    if extra:
        ap.error(f"unrecognized arguments: {' '.join(extra)}")
    return {"run": _cmd_run, "plot": _cmd_plot}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
