"""Experiment kinds, one module each (``kind: simulate | orbit_forces | sweep``).

Each module defines ``KIND``, an object following `base.Kind`, and is listed once in
`twolink.experiment.registry.KINDS`.
"""
