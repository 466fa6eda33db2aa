"""SDFormat models for eyehand (arms, suction tool, phone parts, targets, table).

The folder is a ROS-style package named ``eyehand`` (see ``package.xml``), so
after ``parser.package_map().Add("eyehand", str(models_dir()))`` the files load
as ``package://eyehand/<file>.sdf``.
"""

import pathlib


def models_dir() -> pathlib.Path:
    """Return the folder containing the model files (and package.xml)."""
    return pathlib.Path(__file__).resolve().parent
