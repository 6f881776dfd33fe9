"""Serial robots: URDF import, the serial MDH+β model, the independent product-of-exponentials
referee, and the analysis of a serial chain.

urdf (reading a URDF) -> robot (SerialRobot, built from a URDF or from axes) -> conditions (the exact
conditions its numbers show); model (MDH+β kinematics), referee (independent POE), analysis (the report).
"""
