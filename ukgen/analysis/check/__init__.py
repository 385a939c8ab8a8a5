"""`ukgen check`: steady-state feasibility, minimal conflicts, rank along the way (CasADi IPOPT); the entry point is `run.check_file`."""
