"""Kinematics: rotations, geometry, IK and Jacobians, the FK kernels and solver, the network."""
