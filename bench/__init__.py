"""ukgen benchmarks (run with ``python bench/run.py [--quick]`` or ``python -m bench.run``; see docs/performance.md).

Layout: ``run.py`` is the runner (options, family selection, header, targets, JSON); one
module per measurement family, each defining ``FAMILY`` (``cpercall`` C per call, ``opcounts``
operation counts, ``pybench`` NumPy / lambdify throughput, ``scaling`` build scaling);
shared pieces: ``context`` (Context, Family), ``specbench`` (one spec's implementations),
``cbench`` (the C timing program), ``casadi_ref``, ``naive``, ``common``, ``environment``.
A new family: a module with ``FAMILY = Family(...)`` and its name in ``run.FAMILY_MODULES``.
"""
