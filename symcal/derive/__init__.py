"""The paper's derivation, symbolic and exact: frames (Eq. 1), error twists and the minimal
model (Eq. 2, §2.2, Eq. 5), the limb wrenches (Eq. 7), the zero-virtual-work test and the
counts (Eqs. 9-18), and the variety of motions a limb's conditions allow.
"""
