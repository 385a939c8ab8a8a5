"""Stage 4, code: the strict printers, the C, NumPy and CasADi emitters (templates in the top-level templates/), the build, the in-process runtime."""
