"""The README's Python section runs as written, for every built-in scenario."""

import re
from pathlib import Path

import numpy as np
import pytest

from eyehand.diagrams.scenario import builtin_scenarios
from eyehand.diagrams.station import cell_models, station_of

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
    # Half a second simulated, and the task Diagram's arm.X_WG is the station's: the cup frame G's pose in the
    # plant at that instant, to round-off (1e-12 m: the same kinematics evaluated twice).
    context = namespace["simulator"].get_context()
    assert context.get_time() == pytest.approx(0.5)
    plant = station_of(namespace["diagram"]).GetSubsystemByName("plant")
    cup_G = plant.GetFrameByName("G", cell_models(namespace["diagram"]).cup)
    X_WG_plant = cup_G.CalcPoseInWorld(plant.GetMyContextFromRoot(context)).GetAsMatrix4()
    np.testing.assert_allclose(namespace["X_WG"].GetAsMatrix4(), X_WG_plant, atol=1e-12)
