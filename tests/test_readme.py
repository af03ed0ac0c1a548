"""The README's API tour runs and its result is what it claims (period equals the free-draining theory)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_tour_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    tour = [b for b in blocks if "FibreSimulation" in b]
    assert tour, "the README must keep its API tour"
    exec(compile(tour[0], "README.md", "exec"), {})
    out = capsys.readouterr().out
    period, theory = map(float, re.search(r"period ([\d.]+), free-draining rigid theory ([\d.]+)", out).groups())
    assert abs(period / theory - 1) < 5e-3


def test_readme_reporter_example_follows_jeffery(tmp_path, monkeypatch, capsys):
    """The README's openmm.app.Simulation example: this package's System and integrator driven
    by OpenMM's Simulation, with ObservablesReporter writing orientation and a2. Checked against
    Jeffery's orbit (analysis.theory.integrate_jeffery) at the rod's free-draining effective
    aspect ratio, the ratio at which a rigid rod follows it exactly: a stiff rod stays within
    1e-2, and a2 = P P^T of the Jeffery orientation for a single particle."""
    import numpy as np

    from openmm_fibre.analysis.theory import integrate_jeffery
    from openmm_fibre.io.output import read_observables

    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    example = [b for b in blocks if "ObservablesReporter" in b]
    assert example, "the README must keep its reporter example"
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(example[0], "README.md", "exec"), scope)
    out = capsys.readouterr().out
    frames, strain = re.search(r"(\d+) frames to strain ([\d.]+)", out).groups()
    assert int(frames) == 20 and float(strain) == 10.0
    assert float(re.search(r"largest \|P - P_Jeffery\| ([\d.e+-]+)", out).group(1)) < 1e-2
    obs = read_observables(tmp_path / "reporter_observables.h5")
    rod = scope["rod"]
    np.testing.assert_allclose(obs["strain"], 0.5 * np.arange(1, 21), atol=1e-9)
    _, P = integrate_jeffery(rod.orientation(), 10.0, scope["flow"].unit_gradient, rod.effective_aspect_ratio,
                             t_eval=obs["strain"])
    np.testing.assert_allclose(obs["a2"], np.einsum("fi,fj->fij", P, P), atol=1e-2)
    assert obs["attrs"]["complete"]
