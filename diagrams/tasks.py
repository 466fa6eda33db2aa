"""Task builders: the station (:func:`eyehand.diagrams.station.make_station`) and what its task adds on top.

:func:`make_task_diagram` looks up the builder of ``scenario.task`` in :data:`TASK_BUILDERS`. Every task Diagram
holds the station as its subsystem "station" and exports the station's outputs under their names; each builder's
docstring lists what else it adds and exports.
"""

from __future__ import annotations

from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder

from eyehand.diagrams.assembly import (
    make_assembly_diagram,
    make_pbvs_diagram,
    make_target_look_then_move_diagram,
    make_truth_diagram,
)
from eyehand.diagrams.scenario import Scenario
from eyehand.diagrams.station import (
    command_by_pose,
    command_by_twist,
    export_outputs_of,
    hold_start_pose,
    make_station,
    suction_off,
)


def make_hold_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Task "hold": the arm keeps ``X_WG_start`` with the suction off (the cell at rest, for pictures and
    physics checks). Exports the station's outputs."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    hold_start_pose(builder, station, scenario)
    export_outputs_of(builder, station)
    diagram = builder.Build()
    diagram.set_name("hold")
    return diagram


def make_calibrate_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Task "calibrate": the calibration procedure (:mod:`eyehand.diagrams.calibration_run`) moves the tool by
    fixing the input ``arm.X_WG_command`` (RigidTransform); the suction stays off. Exports the station's
    outputs."""
    return _driven_from_outside(scenario, meshcat, "calibrate", "arm.X_WG_command", command_by_pose)


# One builder per task; each takes (scenario, *, meshcat) and returns a Diagram holding the station.
TASK_BUILDERS = {
    "hold": make_hold_diagram,
    "calibrate": make_calibrate_diagram,
    "pick_place_truth": make_truth_diagram,
    "look_then_move": make_assembly_diagram,
    "look_and_move": make_assembly_diagram,
    "pbvs_track": make_pbvs_diagram,
    "target_look_then_move": make_target_look_then_move_diagram,
}


def make_task_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """The Diagram that runs ``scenario``'s task: the station and the task's systems (see TASK_BUILDERS)."""
    return TASK_BUILDERS[scenario.task](scenario, meshcat=meshcat)


def make_twist_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """The station taking its tool twist from the input ``arm.V_WG_command`` ([w; v] of G in W, rad/s and m/s),
    suction off, whatever the task: a servo studied apart from the Supervisor (eyehand.diagrams.analysis).
    Exports the station's outputs."""
    return _driven_from_outside(scenario, meshcat, "twist", "arm.V_WG_command", command_by_twist)


def _driven_from_outside(scenario: Scenario, meshcat, name: str, command_port: str, command) -> Diagram:
    """The station with its input ``command_port`` exported for the caller to drive (``command``: which of the
    arm's commands it follows), the suction off, its outputs exported; named ``name``."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    builder.ExportInput(station.GetInputPort(command_port), command_port)
    command(builder, station)
    suction_off(builder, station)
    export_outputs_of(builder, station)
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram
