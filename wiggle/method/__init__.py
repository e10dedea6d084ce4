"""The method's mathematics (paper section II, eqs. 1-9), pure numpy/scipy on arrays, no I/O.

Windowed covariance, the fast symmetric 3x3 eigensolver, stiffness from covariance, the batch
and streaming kernels, haptic feedback, rotations, SPD matrix functions and log-Euclidean blends.
May import of wiggle's only the shared ground: ``wiggle.params``, ``wiggle.errors``, ``wiggle.limits``.
"""
