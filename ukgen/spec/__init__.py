"""Stage 1, the spec: YAML with positions, the whitelist expression parser, the spec dataclasses and loader, scaffolds."""
