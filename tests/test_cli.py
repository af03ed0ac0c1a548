"""Acceptance 7: every bad input gives one clear line naming the problem and exit code 2."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from openmm_fibre.cli import main

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
[fluid]
viscosity = 5.0
[flow]
kind = "shear"
rate = 1.0
[integrator]
kind = "overdamped"
dt = 1e-3
strain = 0.2
[output]
interval = 0.1
[[particles]]
species = "square_rod"
levels = 4
"""


def prim_line(i, xyz, bonds=(), E=100.0, G=50.0):
    ids = list(bonds) + [0] * (30 - len(bonds))
    es = [E if b else 0.0 for b in ids]
    gs = [G if b else 0.0 for b in ids]
    return " ".join(map(str, [i, *xyz, *ids, *es, *gs]))


GOOD_PRIM = "\n".join([prim_line(1, (0, 0, 0), [2]), prim_line(2, (2.5, 0, 0), [3]), prim_line(3, (5, 0, 0))])


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_scenario_runs(tmp_path, capsys):
    code, err = run_cli(capsys, "run", write(tmp_path, GOOD), "--output", tmp_path / "out", "--quiet")
    assert code == 0, err


BAD_SCENARIOS = [
    ("unknown key", GOOD.replace("viscosity = 5.0", "viscosity = 5.0\ncolour = 1"), "[fluid] colour: unknown key"),
    ("unknown section", GOOD + "\n[wake]\non = true\n", "top level wake: unknown key"),
    ("unknown species", GOOD.replace('"square_rod"', '"banana"'), "unknown species 'banana'"),
    ("wrong type", GOOD.replace("viscosity = 5.0", 'viscosity = "thick"'), "[fluid] viscosity: must be a number"),
    ("out of range", GOOD.replace("viscosity = 5.0", "viscosity = -1.0"), "[fluid] viscosity: must be > 0"),
    ("bad flow kind", GOOD.replace('kind = "shear"', 'kind = "swirl"'), "[flow] kind: must be one of"),
    ("missing key", GOOD.replace("dt = 1e-3\n", ""), "[integrator] dt: is required"),
    ("dt vs interval", GOOD.replace("interval = 0.1", "interval = 0.1234"), "whole number"),
    ("mass for overdamped", GOOD.replace("dt = 1e-3", "dt = 1e-3\nsubunit_mass = 0.1"), "only used by kind"),
    ("builder range", GOOD.replace("levels = 4", "levels = 1"), "levels"),
    ("builder key", GOOD.replace("levels = 4", "levls = 4"), "levls: unknown key for species 'square_rod'"),
    ("builder type", GOOD.replace("levels = 4", "levels = 4.5"), "levels"),
    ("orientation", GOOD.replace("levels = 4", "levels = 4\norientation = [0, 0]"), "orientation: must be a list of 3"),
    ("not toml", "[fluid\nviscosity = 5", "not valid TOML"),
    ("no particles", GOOD[: GOOD.index("[[particles]]")], "at least one particle"),
    ("traceful gradient", GOOD.replace('kind = "shear"', 'kind = "gradient"\ntensor = [[1,0,0],[0,1,0],[0,0,1]]'),
     "traceless"),
    ("unstable dt", GOOD.replace("dt = 1e-3", "dt = 0.05"), "above the stability limit"),
    ("missing file", GOOD.replace('species = "square_rod"\nlevels = 4', 'species = "file"\nfile = "nope.prim"'),
     "no such particle file"),
]


@pytest.mark.parametrize("label,text,expected", BAD_SCENARIOS, ids=[b[0] for b in BAD_SCENARIOS])
def test_bad_scenario_gives_one_line_and_exit_2(tmp_path, capsys, label, text, expected):
    out = tmp_path / "out"
    code, err = run_cli(capsys, "run", write(tmp_path, text), "--output", out, "--quiet")
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith("openmm-fibre: error: ")
    assert expected in err[0], err[0]
    # refused before anything ran: nothing written
    assert not (out / "observables.h5").exists()


def _prim_with(lines):
    return "\n".join(lines) + "\n"


BAD_PRIM = [
    ("column count", _prim_with([prim_line(1, (0, 0, 0)), "2 2.5 0 0 1 2 3"]), ":2:", "column"),
    ("missing id", _prim_with([prim_line(1, (0, 0, 0), [7]), prim_line(2, (2.5, 0, 0))]), ":1:", "7"),
    ("self bond", _prim_with([prim_line(1, (0, 0, 0), [1]), prim_line(2, (2.5, 0, 0))]), ":1:", "itself"),
    ("negative modulus", _prim_with([prim_line(1, (0, 0, 0), [2], E=-5.0), prim_line(2, (2.5, 0, 0))]), ":1:",
     "negative"),
    ("overlap", _prim_with([prim_line(1, (0, 0, 0), [2]), prim_line(2, (0.5, 0, 0))]), ":", "overlap"),
]


@pytest.mark.parametrize("label,prim,where,word", BAD_PRIM, ids=[b[0] for b in BAD_PRIM])
def test_bad_particle_file_names_line_and_reason(tmp_path, capsys, label, prim, where, word):
    write(tmp_path, prim, "p.prim")
    text = GOOD.replace('species = "square_rod"\nlevels = 4', 'species = "file"\nfile = "p.prim"')
    code, err = run_cli(capsys, "run", write(tmp_path, text), "--output", tmp_path / "out", "--quiet")
    assert code == 2 and len(err) == 1, err
    assert "p.prim" + where in err[0] and word in err[0].lower(), err[0]


def test_good_particle_file_runs(tmp_path, capsys):
    write(tmp_path, GOOD_PRIM, "p.prim")
    text = GOOD.replace('species = "square_rod"\nlevels = 4', 'species = "file"\nfile = "p.prim"')
    code, err = run_cli(capsys, "run", write(tmp_path, text), "--output", tmp_path / "out", "--quiet")
    assert code == 0, err


def test_other_commands_refuse_bad_input(tmp_path, capsys):
    assert run_cli(capsys, "plot", tmp_path)[0] == 2
    code, err = run_cli(capsys, "run", tmp_path / "none.toml", "--output", tmp_path / "o")
    assert code == 2 and "no such scenario file" in err[0]
    code, err = run_cli(capsys, "species", "square_rod", "--levels", "1", "--output", tmp_path / "r.prim")
    assert code == 2 and len(err) == 1 and "levels" in err[0]
    code, err = run_cli(capsys, "species", "square_rod", "--colour", "3", "--output", tmp_path / "r.prim")
    assert code == 2 and "colour" in err[0]
    cfg = write(tmp_path, GOOD)
    code, err = run_cli(capsys, "run", cfg, "--output", tmp_path / "fresh", "--resume")
    assert code == 2 and "no checkpoint" in err[0]
    assert run_cli(capsys, "run", cfg, "--output", tmp_path / "twice", "-q")[0] == 0
    code, err = run_cli(capsys, "run", cfg, "--output", tmp_path / "twice", "-q")
    assert code == 2 and "already holds a run" in err[0]


def test_species_command_writes_a_readable_file(tmp_path, capsys):
    from openmm_fibre.particles.primitive import read_primitive

    code, _ = run_cli(capsys, "species", "square_rod", "--levels", "5", "--E", "1000", "--output", tmp_path / "r.prim")
    assert code == 0
    sp = read_primitive(tmp_path / "r.prim")
    assert sp.n_subunits == 20 and set(sp.E) == {1000.0}


def test_exit_code_from_a_real_process(tmp_path):
    """The installed entry point path: a subprocess gets exit code 2 and no traceback."""
    cfg = write(tmp_path, GOOD.replace("viscosity = 5.0", "viscosity = 0"))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "openmm_fibre.cli", "run", str(cfg), "--output", str(tmp_path / "o")],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and p.stderr.strip().count("\n") == 0
    assert "[fluid] viscosity: must be > 0" in p.stderr


# -- defects fixed with the typed scenario and the CLI rewrite ---------------------------------
def test_a_misspelt_key_is_named_with_the_valid_one(tmp_path, capsys):
    """A misspelling used to be reported as the correct key missing ("viscosity: is required")."""
    code, err = run_cli(capsys, "run", write(tmp_path, GOOD.replace("viscosity", "viscosty")), "-o", tmp_path / "o")
    assert code == 2 and len(err) == 1, err
    assert "[fluid] viscosty: unknown key" in err[0] and "did you mean 'viscosity'" in err[0], err[0]
    code, err = run_cli(capsys, "run", write(tmp_path, GOOD.replace("levels", "levls")), "-o", tmp_path / "o")
    assert code == 2 and "levls: unknown key for species 'square_rod'" in err[0] and "'levels'" in err[0], err[0]


def test_a_directory_is_called_a_directory(tmp_path, capsys):
    code, err = run_cli(capsys, "run", tmp_path, "-o", tmp_path / "o")
    assert code == 2 and len(err) == 1 and "is a directory" in err[0] and "no such" not in err[0], err
    code, err = run_cli(capsys, "flow", "check", tmp_path)
    assert code == 2 and len(err) == 1 and "is a directory" in err[0] and "no such" not in err[0], err
    code, err = run_cli(capsys, "species", "square_rod", "--output", tmp_path)
    assert code == 2 and len(err) == 1 and "is a directory" in err[0] and "Errno" not in err[0], err


def test_resume_and_overwrite_together_are_refused(tmp_path, capsys):
    """Both flags used to be accepted, and a run in the folder silently resumed."""
    code, err = run_cli(capsys, "run", write(tmp_path, GOOD), "-o", tmp_path / "r", "--resume", "--overwrite")
    assert code == 2 and len(err) == 1 and "--resume and --overwrite" in err[0], err
    assert not (tmp_path / "r").exists()


SUSPENSION = GOOD[: GOOD.index("[[particles]]")].replace("[output]", "[cell]\nsize = [12, 12, 12]\n[output]")


def test_suspension_max_attempts_is_a_real_key(tmp_path, capsys):
    """The placement failure tells the user to raise max_attempts: the key exists, reaches
    random_suspension (a one-trial limit fails where the default does not) and is in the message."""
    from openmm_fibre.scenario import parse_scenario

    text = SUSPENSION + '[suspension]\nspecies = "chain"\nn = 4\ncount = 12\nseed = 3\n'
    assert len(parse_scenario(text).particles) == 12
    code, err = run_cli(capsys, "run", write(tmp_path, text + "max_attempts = 1\n"), "-o", tmp_path / "b", "-q")
    assert code == 2 and len(err) == 1, err
    assert "[suspension]" in err[0] and "1 random trials" in err[0] and "raise max_attempts" in err[0], err[0]
    code, err = run_cli(capsys, "run", write(tmp_path, text + "max_attempts = 0\n"), "-o", tmp_path / "c", "-q")
    assert code == 2 and "[suspension] max_attempts: must be >= 1, got 0" in err[0], err


def _help(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    assert e.value.code == 0
    return capsys.readouterr().out


def test_help_lists_builders_geometries_and_their_options(capsys):
    """Every builder and geometry, and every keyword of its signature, appears in the help."""
    import inspect

    from openmm_fibre import __version__
    from openmm_fibre.flows.stokes import GEOMETRIES
    from openmm_fibre.particles.builders import BUILDERS

    out = _help(capsys, "species", "--help")
    for name, fn in BUILDERS.items():
        assert f"  {name}: " in out, name
        for key in inspect.signature(fn).parameters:
            assert "--" + key.replace("_", "-") in out, (name, key)
    out = _help(capsys, "flow", "--help")
    assert "openmm_fibre.flows.stokes" not in out  # no longer sends the user to the source
    for name, fn in GEOMETRIES.items():
        assert f"  {name}: " in out, name
        for key in inspect.signature(fn).parameters:
            assert "--" + key.replace("_", "-") in out, (name, key)
    out = _help(capsys, "--help")
    assert "How a person drives it" not in out and "example:" in out  # the old one-line leftover
    for command in ("run", "plot", "species", "flow", "schema"):
        assert f"    {command} " in out, command
    assert _help(capsys, "--version").strip() == f"openmm-fibre {__version__}"


def test_a_library_bug_shows_its_traceback(tmp_path, capsys, monkeypatch):
    """A ValueError raised deep inside is a bug, not a user error: it propagates (traceback and
    exit 1 from the command); a bad scenario in the same run is still one line and exit 2."""
    from openmm_fibre.engines.simulation import FibreSimulation

    def broken(self, *a, **k):
        raise ValueError("a bug deep inside")

    monkeypatch.setattr(FibreSimulation, "__init__", broken)
    with pytest.raises(ValueError, match="a bug deep inside"):
        main(["run", str(write(tmp_path, GOOD)), "-o", str(tmp_path / "o"), "-q"])
    code, err = run_cli(capsys, "run", write(tmp_path, GOOD.replace("5.0", "-5.0")), "-o", tmp_path / "o2")
    assert code == 2 and len(err) == 1 and "[fluid] viscosity: must be > 0" in err[0]
    script = ("import sys; from openmm_fibre.engines.simulation import FibreSimulation as F\n"
              "def broken(self, *a, **k): raise KeyError('a bug deep inside')\n"
              "F.__init__ = broken\nfrom openmm_fibre.cli import main\nsys.exit(main(sys.argv[1:]))")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", script, "run", str(write(tmp_path, GOOD)), "-o", str(tmp_path / "o3")],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 1 and "Traceback" in p.stderr and "KeyError: 'a bug deep inside'" in p.stderr, p.stderr


def test_output_paths_that_cannot_be_written_are_one_line(tmp_path, capsys):
    code, err = run_cli(capsys, "schema", "--output", tmp_path / "no" / "such" / "s.json")
    assert code == 2 and len(err) == 1 and "does not exist" in err[0], err
    code, err = run_cli(capsys, "species", "chain", "--n", "3", "--output", tmp_path / "none" / "c.prim")
    assert code == 2 and len(err) == 1 and "does not exist" in err[0], err


def test_verbose_shows_the_default_choices(tmp_path, capsys):
    """-v prints the package's INFO messages (here the defaults the scenario took, logged before
    the particles are built) on stderr; without it only the error line is there."""
    cfg = write(tmp_path, GOOD.replace('species = "square_rod"\nlevels = 4', 'species = "file"\nfile = "nope.prim"'))
    code, err = run_cli(capsys, "run", cfg, "-o", tmp_path / "a")
    assert code == 2 and len(err) == 1 and "no such particle file" in err[0], err
    for argv in (("-v", "run", cfg), ("run", cfg, "--verbose")):
        code, err = run_cli(capsys, *argv, "-o", tmp_path / "b")
        assert code == 2 and "no such particle file" in err[-1], err
        assert any("INFO" in line and "[integrator] scheme = 'euler' (default)" in line for line in err), err
        assert any("[output] checkpoint_interval = 0.1 (default)" in line for line in err), err
