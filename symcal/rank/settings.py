"""The true rank's settings: the bounds of the number of sampled configurations.  A light
module (no numpy): the command line's parser reads the bounds of ``analyze --configs`` from here.
"""

__all__ = ["MAX_CONFIGS", "MIN_CONFIGS"]

#: The number of configurations is never raised beyond this.  Enough for every
#: supported mechanism: at most 7 limbs (G-K families), each of rank at most
#: 4 n_r + 2 n_p + 6 <= 30 with at least one row per configuration, so fewer than
#: 40 configurations saturate the rank with the margin.
MAX_CONFIGS = 100
#: Smallest number of configurations used.
MIN_CONFIGS = 3
