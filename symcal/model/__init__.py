"""What a machine is, as the user describes it: error parameters (Eq. 1, Hayati's β) and the
Eq. 2 table of their unit twists, limbs as chains of 1-DOF joints with their conditions, the
catalog of built-in limbs, mechanisms, the twist/wrench convention, and the TOML spec parser.
"""
