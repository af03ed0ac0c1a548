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
