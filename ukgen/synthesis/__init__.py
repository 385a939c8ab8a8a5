"""Stage 3, the controller: the plan (tau = p1 + p2 + p3 and the adaptive law), the CSE kernel, the k x k solves and their conditioning."""
