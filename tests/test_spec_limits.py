"""Size limits (ukgen/core/limits.py): each oversized spec fails fast, at its line, with a clear message;
what the limits must still allow (1024 robots, the example specs) is allowed."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

import ukgen
from ukgen.core import limits
from ukgen.symbolic.budget import derivative_size
from ukgen.core.errors import SpecError
from ukgen.spec.parser import parse
from ukgen.spec.scaffold import scaffold_formation

ROOT = Path(__file__).resolve().parents[1]

SYSTEM = """\
version: 1
name: arm
parameters:
  m: 1
system:
  coordinates: [q1, q2]
  M: [[m, 0], [0, m]]
constraints:
  - name: s
    servo:
      h: HHH
      gain: 1
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
simulation:
  initial: {q: [0, 0]}
"""


def fails_fast(text: str, needle: str | None, path: str | None, pattern: str, limit_s: float = 10.0) -> SpecError:
    """Load + model + derive must raise a SpecError at ``needle``'s line within ``limit_s`` seconds."""
    start = time.process_time()  # CPU time: a guard against runaway work, not a speed target
    with pytest.raises(SpecError) as info:
        ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, "x.yaml")))
    assert time.process_time() - start < limit_s, "not fast"
    msg = str(info.value)
    if needle is not None:
        line = text[:text.index(needle)].count("\n") + 1
        assert msg.startswith(f"x.yaml:{line}:"), msg
    if path is not None:
        assert f": {path}: " in msg, msg
    assert pattern in msg, msg
    return info.value


def test_product_of_200_factors_is_rejected_by_the_budget():
    h = "*".join(f"(q1 + {i})" for i in range(1, 201))
    text = SYSTEM.replace("HHH", h)
    assert len(text) < 2500  # the short spec of the report
    fails_fast(text, "h: ", "constraints[0].servo.h", "too large to differentiate", limit_s=5)


def test_budget_estimate_grows_like_the_true_derivative():
    """The estimate must grow with the real second derivative's size (cubically for a product)."""
    names = ["q1", "q2", "t"]
    sizes = [derivative_size(parse("*".join(f"(q1+{i})" for i in range(1, n + 1)), names), names) for n in (10, 20, 40)]
    assert sizes[1] / sizes[0] > 5 and sizes[2] / sizes[1] > 6  # about 2**3 per doubling
    # linear things stay linear: a sum of 1000 terms is cheap
    assert derivative_size(parse("+".join(["q1*q2"] * 250), names), names) < limits.MAX_DERIVATIVE_SIZE
    # an expression without coordinates costs nothing
    assert derivative_size(parse("(q2 + 1)**2", ["q1", "q2"]), ["q1"]) == 0


def test_example_specs_are_well_inside_the_budget():
    for path in sorted((ROOT / "specs").glob("*.yaml")):
        spec = ukgen.load_spec(path)
        var = spec.coordinates + ["t"]
        for cs in spec.constraints:
            for value in cs.fields.values():
                for f in value if isinstance(value, list) else [value]:
                    if hasattr(f, "expr"):
                        assert derivative_size(f.expr, var) * 10 < limits.MAX_DERIVATIVE_SIZE, (path, cs.name)


def test_file_size_limit(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("version: 1\nname: x\nparameters:\n" + "".join(f"  p{i}: 1\n" for i in range(1_000_000)))
    start = time.process_time()  # CPU time: a guard against runaway work, not a speed target
    with pytest.raises(SpecError, match="larger than 1048576 bytes"):
        ukgen.load_spec(big)
    assert time.process_time() - start < 2
    # a 5000-robot formation from the scaffold is over the size limit too (it is about 2 MB)
    assert len(scaffold_formation(5000, "chain", 2).encode()) > limits.MAX_FILE_BYTES


def test_limits_leave_room_for_1024_robots():
    """Issue 19 wants formations of 64 to 1024 robots: the scaffold's largest must pass every limit."""
    assert limits.MAX_ROBOTS >= 1024
    assert limits.MAX_COORDINATES >= 3 * 1024
    for topology in ("chain", "ring", "grid"):
        assert len(scaffold_formation(1024, topology, 3).encode()) < limits.MAX_FILE_BYTES, topology


def test_too_many_robots():
    robots = "".join(f"    - {{name: r{i}, mass: 1, position: [{i}, 0]}}\n" for i in range(limits.MAX_ROBOTS + 1))
    text = ("version: 1\nname: f\nformation:\n  robots:\n" + robots
            + "constraints:\n  - name: s\n    servo: {h: x1, gain: 1}\n"
            + "controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}\n")
    fails_fast(text, "- {name: r0", "formation.robots", f"{limits.MAX_ROBOTS + 1} robots: at most {limits.MAX_ROBOTS}")


def test_too_many_parameters():
    params = "".join(f"  p{i}: 1\n" for i in range(limits.MAX_PARAMETERS + 1))
    text = SYSTEM.replace("  m: 1\n", "  m: 1\n" + params).replace("HHH", "q1")
    fails_fast(text, "  m: 1", "parameters", f"at most {limits.MAX_PARAMETERS}")


def test_too_many_phi_hat_entries():
    phi = "[" + ", ".join(["1"] * (limits.MAX_PHI_HAT + 1)) + "]"
    text = SYSTEM.replace("alpha0: 5}", f"alpha0: 5, phi_hat: {phi}}}").replace("HHH", "q1")
    fails_fast(text, "controller:", "controller.phi_hat", f"at most {limits.MAX_PHI_HAT}")


def test_more_constraints_than_coordinates_fails_before_parsing_them():
    rows = "".join(f"  - name: c{i}\n    servo: {{h: 'q1 + {i}', gain: 1}}\n" for i in range(300))
    text = SYSTEM.replace("HHH", "q1").replace("controller:", rows + "controller:")
    fails_fast(text, "- name: c1\n", "constraints[2]", "k <= n")


@pytest.mark.parametrize("h,pattern", [
    ("'" + "+".join(["q1"] * 3000) + "'", "too long"),  # Python's parser gives up here
    ("'" + "+".join(["q1"] * 2500) + "'", "2499 operators in one chain (at most 2000"),
    ("'" + "sin(" * 150 + "q1" + ")" * 150 + "'", "nested too deeply (at most 40"),
    ("'" + "**".join(["q1"] * 100) + "'", "nested too deeply (at most 40"),
    ("'" + "q1 + " * 5000 + "q1'", "expression too long: 25002 characters"),
])
def test_expression_size_limits(h, pattern):
    text = SYSTEM.replace("HHH", h)
    err = fails_fast(text, "h: ", "constraints[0].servo.h", pattern)
    assert err.location is not None and err.location.col is not None and err.location.col >= 10


def test_deep_yaml_is_located():
    text = SYSTEM.replace("  m: 1\n", "  m: " + "[" * 2000 + "]" * 2000 + "\n").replace("HHH", "q1")
    start = time.process_time()  # CPU time: a guard against runaway work, not a speed target
    fails_fast(text, "  m: [", None, "nested too deeply (at most 32", limit_s=5)
    assert time.process_time() - start < 5
    block = "".join("  " * i + f"k{i}:\n" for i in range(1, 60))
    fails_fast("version: 1\n" + block, "k32:", None, "nested too deeply")


def test_simulation_step_limit():
    text = SYSTEM.replace("HHH", "q1").replace("simulation:\n", "simulation:\n  t_final: 1e300\n  dt: 1e-3\n")
    fails_fast(text, "dt: 1e-3", "simulation.dt", f"at most {limits.MAX_SIMULATION_STEPS}")
