"""Numeric instances of a mechanism: the data of an instance (instance), its construction from a
seed (build) or from given geometry (given), the closure equations (kinematics, closure), Newton's
closing (newton), forward and inverse kinematics (forward, inverse), configuration sampling
(sampling), numeric motion checks (motion) and plots (plot).
"""
