"""cppcheck on the C of specs with ``actuators`` (issue 17) and of a constant-mass spec, with the flags of
tests/test_embedded.py. No suppressions: a finding is fixed in the generator."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import ukgen

from test_embedded import need

ROOT = Path(__file__).resolve().parent.parent
WHEELED = ROOT / "specs" / "wheeled"


# --------------------------------------------------------------------------- cppcheck

CPPCHECK = ["cppcheck", "--enable=warning,style,performance,portability", "--error-exitcode=1", "--std=c99",
            "--quiet"]

#: constant nominal masses and one servo row: the mass test would then be a constant condition (cppcheck
#: knownConditionTrueFalse) and, for a full mass matrix, its leading minors dead locals (unreadVariable)
CONST_MASS_SPECS = {
    "diag": """\
version: 1
name: one_servo
description: One point mass of constant mass in the plane, one servo row.
parameters: {a: 0.5, w: 1.0}
system:
  coordinates: [x, y]
  M: {diag: [2.0, 2.0]}
constraints:
  - name: follow
    servo: {h: x - a*sin(w*t), gain: 2.0}
controller: {kappa: 2, lambda: 0.1, k1: 1, k2: 0.5, alpha0: 1}
simulation: {t_final: 5, dt: 0.001, initial: {q: [0.1, 0], qd: [0, 0]}}
""",
    "full": """\
version: 1
name: one_servo
description: Three coordinates, a constant full (coupled) mass matrix, one servo row.
parameters: {a: 0.5, w: 1.0}
system:
  coordinates: [x, y, z]
  M: [[2.0, 0.5, 0], [0.5, 2.0, 0.1], [0, 0.1, 1.0]]
constraints:
  - name: follow
    servo: {h: x + y - a*sin(w*t), gain: 2.0}
controller: {kappa: 2, lambda: 0.1, k1: 1, k2: 0.5, alpha0: 1}
simulation: {t_final: 5, dt: 0.001, initial: {q: [0.1, 0, 0], qd: [0, 0, 0]}}
""",
}


def _cppcheck(folder: Path, name: str) -> None:
    res = subprocess.run([*CPPCHECK, f"{name}.c", f"{name}.h"], cwd=folder, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0 and not res.stderr.strip(), f"cppcheck on {name}:\n{res.stderr}{res.stdout}"


@pytest.mark.parametrize("precision", ["double", "float"])
def test_cppcheck_clean_actuators(precision, tmp_path):
    """unicycle_circle (actuators, limits, a plant constraint, numeric masses; about 6 s CPU). The two
    formations take cppcheck 2.10 minutes (diffdrive_mixed 131 s CPU, unicycle_triangle > 4 min): not
    run here."""
    need("cppcheck")
    for fn, text in ukgen.load(WHEELED / "unicycle_circle.yaml").generate(precision=precision).items():
        (tmp_path / fn).write_text(text, encoding="utf-8")
    _cppcheck(tmp_path, "unicycle_circle")


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("mass", sorted(CONST_MASS_SPECS))
def test_cppcheck_clean_constant_mass(mass, precision, tmp_path):
    need("cppcheck")
    spec = tmp_path / "one_servo.yaml"
    spec.write_text(CONST_MASS_SPECS[mass], encoding="utf-8")
    for fn, text in ukgen.load(spec).generate(precision=precision).items():
        (tmp_path / fn).write_text(text, encoding="utf-8")
    _cppcheck(tmp_path, "one_servo")
