"""Physical bounds on what wiggle reads and what it is asked to make.

A value past these is a unit mistake, a corrupt file or a typo, not a demonstration: it is
refused with one line naming the limit, before any work or allocation, instead of
overflowing into NaN, exhausting memory or hanging. SI units.
"""

from __future__ import annotations

#: |position| of any point, deviation or marker, m: a robot's workspace is metres across.
MAX_POSITION_M = 1.0e3
#: |time| of any sample or event, s: about 127 years, so a UNIX time stamp (until 2096) is
#: one, and its nanoseconds fit a signed 64-bit integer (what bags and the viewer store).
MAX_TIME_S = 4.0e9
#: Loop or sample rate, Hz (a haptic servo runs at 1 kHz).
MAX_RATE_HZ = 1.0e5
#: Samples in one sliding window.
MAX_WINDOW_SAMPLES = 1_000_000
#: Stiffness, N/m.
MAX_STIFFNESS_N_PER_M = 1.0e7
#: Force, N.
MAX_FORCE_N = 1.0e3
#: Rows an export may write (a 1 kHz profile of about 14 hours).
MAX_EXPORT_SAMPLES = 50_000_000
#: Repetitions of each reference in a generated study.
MAX_REPETITIONS = 1000
#: The smallest parameter of each unit that means something (a micrometre, a micronewton,
#: a microsecond; 1e-3 N/m, 1e-3 Hz): below, a value is a typo or a unit mistake, and
#: the quantities derived from it (x_hd -> device scale and force gain) overflow.
MIN_PARAMETER = {"m": 1e-6, "N": 1e-6, "s": 1e-6, "N/m": 1e-3, "Hz": 1e-3}
#: Device scale, marker metres per device metre.
SCALE_RANGE = (1e-6, 1e6)
