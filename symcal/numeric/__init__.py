"""Numeric instances of a mechanism: the data of an instance, its construction from a seed or
from given geometry, loop closure, forward and inverse kinematics, configuration sampling,
numeric motion checks, screws and plots.
"""
