"""Exact algebra: the trigonometric ring of joint variables and nominal dimensions, exact and
modular linear algebra over it, and the relations found between error columns.

Decisions that the paper makes symbolically (a zero virtual work, a dependent column) are
made here as identities, never at sample points.
"""
