"""File formats: one module per format read or written.

C3D, TRC, CSV with its sidecar, tables, OpenSim.
"""
