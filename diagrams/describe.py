"""Describing a Diagram: its subsystems, their timing and the ports the Diagram exports."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, System


def update_period(system: System) -> float | str:
    """The system's periodic update period (s), or "continuous" when it has no periodic event.

    Our own systems keep their period in ``period_s``; a discrete MultibodyPlant steps at its time step;
    other Drake discrete systems declare a unique periodic discrete update. A system with none of these
    (continuous state, or stateless and evaluated on demand) is "continuous" in the diagram's timing.
    """
    period = getattr(system, "period_s", None)
    if period is not None:
        return float(period)
    if isinstance(system, MultibodyPlant):
        return float(system.time_step()) if system.time_step() > 0 else "continuous"
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    if attribute is not None:
        return float(attribute.period_sec())
    return "continuous"


def describe_diagram(diagram: Diagram, prefix: str = "") -> dict:
    """A JSON-ready description: for each subsystem its name, update period and exported ports.

    Subsystems of a nested Diagram are listed too, named by their path (``cell/plant``).
    """
    exported: dict[str, dict[str, list]] = {}
    for i in range(diagram.num_input_ports()):
        for system, port_index in diagram.GetInputPortLocators(diagram.get_input_port(i).get_index()):
            entry = exported.setdefault(system.get_name(), {"inputs": [], "outputs": []})
            entry["inputs"].append({"exported_as": diagram.get_input_port(i).get_name(),
                                    "port": system.get_input_port(port_index).get_name()})
    for i in range(diagram.num_output_ports()):
        system, port_index = diagram.get_output_port_locator(diagram.get_output_port(i).get_index())
        entry = exported.setdefault(system.get_name(), {"inputs": [], "outputs": []})
        entry["outputs"].append({"exported_as": diagram.get_output_port(i).get_name(),
                                 "port": system.get_output_port(port_index).get_name()})
    subsystems = []
    for system in diagram.GetSystems():
        name = system.get_name()
        ports = exported.get(name, {"inputs": [], "outputs": []})
        if isinstance(system, Diagram):
            subsystems.extend(describe_diagram(system, prefix=f"{prefix}{name}/")["subsystems"])
            continue
        subsystems.append({
            "name": prefix + name,
            "type": type(system).__name__,
            "update_period_s": update_period(system),
            "exported_inputs": ports["inputs"],
            "exported_outputs": ports["outputs"],
        })
    return {"name": diagram.get_name(), "subsystems": subsystems}


def write_diagram_picture(diagram: Diagram, out_dir: Path) -> Path:
    """Writes ``diagram.dot`` and, with Graphviz's ``dot`` on PATH, ``diagram.png``; returns the picture."""
    dot_file = out_dir / "diagram.dot"
    dot_file.write_text(diagram.GetGraphvizString(max_depth=1))
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError("Graphviz 'dot' is not installed: apt-get install graphviz (make does this as root)")
    png = out_dir / "diagram.png"
    subprocess.run([dot, "-Tpng", "-Gdpi=80", str(dot_file), "-o", str(png)], check=True)
    return png
