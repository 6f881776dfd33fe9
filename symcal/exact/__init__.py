"""Exact algebra: the trigonometric ring of joint variables and nominal dimensions, exact and
modular linear algebra over it, and the relations found between error columns.

Decisions that the paper makes symbolically (a zero virtual work, a dependent column) are
made here as identities, never at sample points.  The modules, bottom to top:
``modular`` (screening and rank certificates over GF(2^61 − 1)), ``ring`` (:class:`~symcal.exact.ring.TrigRing`,
canonical normal forms and half-angle numerators), ``linalg`` (exact null spaces, rank,
span) and ``relations`` (dependencies between reciprocal-product columns, and how their
coefficients are printed).
"""
