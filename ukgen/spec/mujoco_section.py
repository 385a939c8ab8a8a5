"""``simulation.mujoco`` of a spec: which MuJoCo model is the independent plant and how the spec's
coordinates and forces map onto it (checked here for form; resolved against the model by
:mod:`ukgen.sim.mujoco_map`).

.. code-block:: yaml

    simulation:
      mujoco:
        model: mujoco/arm.xml               # relative to the spec's folder
        map:                                # optional
          coordinates: {q1: joint:shoulder, x: body:chassis:x, th: body:chassis:yaw}
          forces: {q1: actuator:shoulder_motor}
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ukgen.core.errors import Location, SpecError
from ukgen.core.fsutil import input_file_problem
from ukgen.spec.yamlnode import Node

#: ``joint:NAME`` or ``body:NAME:x|y|yaw`` (a coordinate's state)
STATE_TARGET = re.compile(r"(joint):([^:\s]+)\Z|(body):([^:\s]+):(x|y|yaw)\Z")
#: ``joint:NAME`` (qfrc_applied on its degree of freedom) or ``actuator:NAME`` (its ctrl)
FORCE_TARGET = re.compile(r"(joint|actuator):([^:\s]+)\Z")


@dataclass
class MapEntry:
    """One map entry as written: the target text and where it stands in the spec."""

    target: str
    location: Location | None = None
    path: str = ""


@dataclass
class MujocoSection:
    model: str | None = None  # as written
    model_path: Path | None = None  # resolved against the spec's folder
    coordinates: dict[str, MapEntry] = field(default_factory=dict)
    forces: dict[str, MapEntry] = field(default_factory=dict)
    location: Location | None = None
    path: str = ""
    model_location: Location | None = None  # where simulation.mujoco.model was written

    def check_model(self) -> None:
        """A located :class:`SpecError` if the spec's model path cannot be read as a file (a directory,
        missing, unreadable): ``file:line:col: simulation.mujoco.model: MuJoCo model PATH: is a directory ...``."""
        if self.model_path is None:
            return
        why = input_file_problem(self.model_path)
        if why:
            raise SpecError(f"MuJoCo model {self.model_path}: {why}", self.model_location, f"{self.path}.model")


def _entries(node: Node, keys: list[str] | None, pattern: re.Pattern, what: str) -> dict[str, MapEntry]:
    """A mapping ``key: target`` whose keys are among ``keys`` (any, when None: checked against the
    model's inputs later) and whose targets match ``pattern``."""
    out: dict[str, MapEntry] = {}
    if keys is None:
        keys = [k for k in node.value if isinstance(k, str)] if node.is_map() else []
    for key, item in node.mapping(optional=keys).items():
        text = item.string().strip()
        if not pattern.match(text):
            raise item.error(f"{text!r} is not a {what}")
        out[key] = MapEntry(text, item.loc, item.path)
    return out


def parse_mujoco_section(node: Node, coordinates: list[str]) -> MujocoSection:
    """Check ``simulation.mujoco`` for form: keys, target syntax. The model path is resolved against
    the folder of the spec file; whether the joints, bodies and actuators exist is checked when the
    model is loaded."""
    m = node.mapping(optional=["model", "map"])
    sec = MujocoSection(location=node.loc, path=node.path)
    if "model" in m:
        sec.model = m["model"].string().strip()
        if not sec.model:
            raise m["model"].error("an empty model path")
        p = Path(sec.model)
        sec.model_path = p if p.is_absolute() else Path(node.file).parent / p
        sec.model_location = m["model"].loc
    if "map" in m and m["map"].value is not None:
        mm = m["map"].mapping(optional=["coordinates", "forces"])
        if "coordinates" in mm:
            sec.coordinates = _entries(mm["coordinates"], coordinates, STATE_TARGET,
                                       "MuJoCo state: write joint:NAME (a hinge or slide joint) or "
                                       "body:NAME:x, body:NAME:y, body:NAME:yaw")
        if "forces" in mm:
            # keys: the coordinates, or the actuator inputs' names of a spec with actuators (checked then)
            sec.forces = _entries(mm["forces"], None, FORCE_TARGET,
                                  "MuJoCo force: write joint:NAME (its qfrc_applied) or actuator:NAME (its ctrl)")
    return sec
