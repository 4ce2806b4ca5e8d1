"""Finite-element model of flexible bodies: 3D Euler-Bernoulli beams (see docs/fe.md).

``sections`` (cross-section properties and stress points), ``beam`` (one 12-DOF element),
``mesh`` (materials, meshes, assembly and mass field integrals for the FFRF).
"""
