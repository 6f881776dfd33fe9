"""Serial robots: URDF import, the serial MDH+β model, the independent product-of-exponentials
referee, and the analysis of a serial chain.
"""
