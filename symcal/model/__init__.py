"""What a machine is, as the user describes it: error parameters (Eq. 1, Hayati's β), limbs
as chains of 1-DOF joints with their conditions, mechanisms, and the TOML spec parser.
"""
