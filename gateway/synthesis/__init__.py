"""Residual filter synthesis: one interface, two methods (:mod:`gateway.synthesis.methods`).

* ``discrete`` (:mod:`gateway.synthesis.discrete`): what the gateway runs.
* ``paper`` (:mod:`gateway.synthesis.paper`): Theorem 1 as printed, with its corrections.

Every design is verified independently (:mod:`gateway.synthesis.verify`) before it is used.
Nothing is imported here, so that loading a design (``gateway.synthesis.design``) does not
pull in the LMI solvers.
"""
