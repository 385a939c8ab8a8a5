"""Stage 6, firmware: the cross-build, the QEMU run, footprint and stack analysis, the support files."""
