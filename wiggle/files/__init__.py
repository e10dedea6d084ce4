"""The file formats and their readers and writers (DESIGN.md section 4).

Sessions and profiles in HDF5, the crash-safe raw log, CSV import, provenance, atomic outputs,
TOML and the shipped presets, parameter files. May import the shared ground and ``wiggle.method``.
"""
