"""Authoring profiles from profiles: ``wiggle compose`` (summed window covariances, eq. 5) and
``wiggle edit`` (trim, time-scale, smooth, splice), each with its history.

May import the shared ground, ``method``, ``files``, ``wiggle.compute`` and ``study``.
"""
