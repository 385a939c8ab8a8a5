"""Shared by every stage: errors, resource limits, atomic file writes, the version."""
