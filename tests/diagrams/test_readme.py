"""The README's Python section runs as written, for every built-in scenario."""

import re
from pathlib import Path

import pytest

from eyehand.diagrams.scenario import builtin_scenarios

README = Path(__file__).parents[2] / "README.md"


def _python_block() -> str:
    section = README.read_text().split("## From Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
def test_the_readme_python_section_runs_for_every_builtin_scenario(name):
    code = _python_block().replace('load_scenario("pick-place-truth")', f'load_scenario("{name}")')
    assert f'load_scenario("{name}")' in code
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 (our own README)
    # Half a second simulated: the tool is where the station says (a pose, the identity's last row).
    assert namespace["simulator"].get_context().get_time() == pytest.approx(0.5)
    assert namespace["X_WG"].GetAsMatrix4()[3].tolist() == [0.0, 0.0, 0.0, 1.0]
