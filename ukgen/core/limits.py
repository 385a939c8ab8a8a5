"""Size limits of the spec language, in one place (documented in the README under "Limits").

Every limit fails fast with a located :class:`ukgen.core.errors.SpecError`. They bound the work an
untrusted spec can cause: the file size bounds the YAML stage, the counts bound the model, and the
derivation budget bounds SymPy (whose cost grows with the size of the first and second
derivatives of each constraint, not with the length of its text).
"""
from __future__ import annotations

#: Bytes of a spec file (``ukgen scaffold`` writes 0.40 MB for a 1024-robot chain, 0.58 MB for a
#: 1024-robot 3-D grid). It also bounds the YAML stage, which reads roughly 0.1 MB per second.
MAX_FILE_BYTES = 1024 * 1024
#: Nesting of YAML collections (a spec needs about 6).
MAX_YAML_DEPTH = 32
#: Digits in one run of digits (a YAML number or a number in an expression); 400 digits is beyond
#: the double range already, so nothing valid is lost (Python refuses ints beyond 4300 digits).
MAX_DIGITS = 400
#: Robots of a formation (issue 19 wants 64 to 1024 robots to build).
MAX_ROBOTS = 1024
#: Coordinates (1024 robots in 3-D).
MAX_COORDINATES = 3072
#: Parameters of a spec.
MAX_PARAMETERS = 4096
#: Entries of ``controller.phi_hat`` (adaptive parameters).
MAX_PHI_HAT = 64
#: Characters of one expression.
MAX_EXPRESSION_CHARS = 20_000
#: Operators in one chain such as ``a + b + c + ...`` (Python's own parser stops near 3000).
MAX_CHAIN = 2_000
#: Nesting of function calls, powers and parenthesised operands in one expression. SymPy's
#: recursive printers and differentiation survive about 60 levels of ``sin(sin(...))``; the
#: derivation budget below usually stops deep nesting first.
MAX_NESTING = 40
#: Exponents of powers with a constant exponent.
MAX_EXPONENT = 1000
#: Magnitude of any number once SymPy has folded the constants (``10**300 * 10**300``): beyond
#: the double range a constant cannot be printed as a C literal.
MAX_NUMBER = 1e300
#: Derivation budget per expression that is differentiated (a constraint's ``h``/``d``, a
#: velocity row): the estimated size of its first and second derivatives (see
#: :mod:`ukgen.symbolic.budget`). The example specs need at most 660; measured builds (CPU time): a
#: product of 20 factors ``(q1+i)`` 8 860 (8 s), of 30 factors 28 890 (37 s); 200 factors 8e6.
MAX_DERIVATIVE_SIZE = 20_000
#: Steps of a simulation (``simulation.t_final / simulation.dt``).
MAX_SIMULATION_STEPS = 10_000_000
