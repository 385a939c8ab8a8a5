"""The Python API: one spec, read once, and every stage's result computed once and kept.

>>> import ukgen
>>> system = ukgen.load("specs/zhu_yang_2022.yaml")   # doctest: +SKIP
>>> ctrl = system.compile(backend="c")                 # doctest: +SKIP

The command line is a thin layer over these calls (``ukgen build`` is :meth:`System.build`,
``ukgen simulate`` is :meth:`System.simulate`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence, Union

from ukgen.codegen.build import BACKENDS, TARGETS, build, emit, generate_files
from ukgen.codegen.runtime import Controller, compile_controller
from ukgen.core.errors import UkgenError
from ukgen.sim.result import DEFAULT_ARRIVAL_TOL, DEFAULT_COND_LIMIT, SimulationResult
from ukgen.sim.simulation import simulate
from ukgen.spec.loader import Spec, load_spec, parse_spec
from ukgen.symbolic.derivation import Derivation, derive
from ukgen.symbolic.model import Model, build_model
from ukgen.synthesis.controller import Plan, synthesize

PathLike = Union[str, Path]


class System:
    """A loaded spec and the results of its pipeline stages (each computed on first use, then cached).

    The cached objects are shared: treat what :meth:`derive`, :meth:`plan` and :meth:`generate` return
    as read-only.
    """

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self._model: Model | None = None
        self._derivation: Derivation | None = None
        self._plan: Plan | None = None
        self._files: dict[tuple[tuple[str, ...], str, str], dict[str, str]] = {}
        self._controllers: dict[tuple[str, str], Controller] = {}

    @classmethod
    def from_text(cls, text: str, filename: str = "<spec>") -> "System":
        """A system from spec text (``filename`` names it in error messages)."""
        return cls(parse_spec(text, filename))

    def __repr__(self) -> str:
        return f"<ukgen.System {self.name!r} from {self.spec.file}: n={self.spec.n}, k={len(self.spec.constraints)}>"

    @property
    def name(self) -> str:
        """The spec's name (the generated files' prefix)."""
        return self.spec.name

    # -- symbolic and synthesis stages --------------------------------------
    def model(self) -> Model:
        """The expanded model: coordinates, parameters, constraint rows."""
        if self._model is None:
            self._model = build_model(self.spec)
        return self._model

    def derive(self) -> Derivation:
        """The SymPy derivation: ``A``, ``b``, ``c``, ``M``, ``C``, ``G``, ``f`` and the uncertainty."""
        if self._derivation is None:
            self._derivation = derive(self.model())
        return self._derivation

    def plan(self) -> Plan:
        """The controller plan the emitters print (kernels, solves, status checks)."""
        if self._plan is None:
            self._plan = synthesize(self.derive())
        return self._plan

    # -- code -----------------------------------------------------------------
    def generate(self, target: str | Sequence[str] = TARGETS, precision: str = "double",
                 backend: str = "ukgen") -> dict[str, str]:
        """The generated files ``{file name: text}``; nothing is written."""
        targets = (target,) if isinstance(target, str) else tuple(dict.fromkeys(target))
        bad = [t for t in targets if t not in TARGETS]
        if bad or not targets:
            raise UkgenError(f"unknown target {bad[0] if bad else '(none)'!r} ({', '.join(TARGETS)})")
        if backend not in BACKENDS:
            raise UkgenError(f"unknown backend {backend!r} ({', '.join(BACKENDS)})")
        if backend == "casadi" and targets != ("c",):
            raise UkgenError("the casadi backend generates C only (target='c')")
        key = (targets, precision, backend)
        if key not in self._files:
            if backend == "casadi":
                self._files[key] = generate_files(self.spec, targets, precision, backend)
            else:
                if precision not in ("double", "float"):
                    raise UkgenError(f"unknown precision {precision!r} (double or float)")
                if precision == "float":  # numbers float cannot hold, located at their line (review F10)
                    from ukgen.spec.floatrange import check_float_range

                    check_float_range(self.spec)
                self._files[key] = emit(self.plan(), targets, precision)
        return dict(self._files[key])

    def build(self, out_dir: PathLike = "generated", target: str | Sequence[str] = TARGETS,
              precision: str = "double", backend: str = "ukgen", check: bool = False) -> tuple[Path, list[str]]:
        """Write the files into ``out_dir/<name>/`` (or, with ``check``, compare them with what is there).

        Returns the folder and the problems found (``check`` only: one entry, with a diff, per stale or
        missing file).
        """
        files = self.generate(target, precision, backend)
        return build(self.spec, out_dir, check=check, files=files)

    def compile(self, backend: str = "c", precision: str = "double") -> Controller:
        """An in-process controller: ``"c"`` (the generated C, compiled into the per-user cache and loaded
        with ctypes) or ``"numpy"`` (the generated module). Both take one state or a batch on a trailing
        axis: ``q`` of shape ``(n,)`` or ``(n, B)``."""
        key = (backend, precision)
        if key not in self._controllers:
            if backend not in ("c", "numpy"):
                raise UkgenError(f"unknown controller backend {backend!r} (c or numpy)")
            if backend == "numpy" and precision != "double":
                raise UkgenError("the NumPy controller computes in double precision only")
            target = "c" if backend == "c" else "numpy"
            self._controllers[key] = compile_controller(self.generate(target, precision), backend)
        return self._controllers[key]

    # -- simulation -----------------------------------------------------------
    def simulate(self, t_final: float | None = None, dt: float | None = None, controller: str = "numpy",
                 integrator: str = "rk4", drop: Sequence[str] = (), progress: bool | None = False,
                 cond_limit: float = DEFAULT_COND_LIMIT, arrival_tol: float = DEFAULT_ARRIVAL_TOL,
                 **options: Any) -> SimulationResult:
        """The closed loop of the true plant with the generated controller (what ``ukgen simulate`` runs;
        write its files with :func:`ukgen.sim.report.write_outputs`). ``t_final`` / ``dt`` default to the
        spec's ``simulation`` section."""
        ctrl = None if drop else self.compile(controller)
        return simulate(self.spec, controller=controller, t_final=t_final, dt=dt, integrator=integrator,
                        drop=drop, progress=progress, cond_limit=cond_limit, arrival_tol=arrival_tol,
                        derivation=self.derive(), ctrl=ctrl, **options)


def load(path: PathLike) -> System:
    """Read and check a spec file (a :class:`ukgen.SpecError` names the file, line and key path)."""
    return System(load_spec(path))
