"""Hand derivations of the Zhu & Yang (2022) example, written from the paper without ukgen's code."""
