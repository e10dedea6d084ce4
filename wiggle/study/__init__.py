"""The user study (DESIGN.md section 5, paper eqs. 10-14 and Table I).

Reference ellipsoids and their sets, the trial metrics, scoring of sessions and profiles, and
the study's statistics. May import the shared ground, ``method``, ``files`` and ``wiggle.compute``.
"""
