"""The true rank: identification matrices over the motions the mechanism can make, the
independent screw referee, the minimal parameter selection, overconstrained mechanisms, and
the analysis report that puts the paper's Eq. 18 beside the true rank.

identification (one configuration, MDH+β) -> referee (independent POE check) -> stacked
(over configurations, rank and gap) -> selection (minimal columns) -> true_rank -> report.
"""
