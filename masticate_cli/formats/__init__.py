"""File formats: one module per format (C3D, TRC, CSV and its sidecar, tables, OpenSim)."""
