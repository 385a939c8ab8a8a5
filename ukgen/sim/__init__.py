"""Stage 5, closed-loop simulation: the true plant, integrators, events, reports and plots."""
