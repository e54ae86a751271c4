"""The puncture task as a declarative state machine: stages, reasons, and the legal transitions.

Stages (ch. 8): approach at constant speed in position control; puncture,
entering force control once the force exceeds the threshold; positioning to
the target depth after the rupture; exit back to the start.  A safety trip
(force, travel beyond the stroke or past the target, sensor fault, watchdog,
no rupture) from any working stage goes to a safe retract.  The compiled supervisor checks every transition
against :data:`TRANSITIONS` and records it with its time and reason; an
illegal one is recorded as such and ends the run in a retract.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stage(IntEnum):
    """Stages of one puncture."""

    APPROACH = 0
    PUNCTURE = 1
    POSITIONING = 2
    EXIT = 3
    DONE = 4
    RETRACT = 5
    TRIPPED = 6


class Reason(IntEnum):
    """Why a transition happened."""

    CONTACT = 0          # force above the switching threshold
    RUPTURE = 1          # force drop detected
    ON_TARGET = 2        # settled at the target depth
    HOME = 3             # back at the start
    FORCE_LIMIT = 4      # force above the safety limit
    TRAVEL_LIMIT = 5     # position beyond the travel limit
    SENSOR_FAULT = 6     # NaN or out-of-range reading
    WATCHDOG = 7         # control loop overrun
    NO_RUPTURE = 8       # no rupture within the allowed time
    NO_CONTACT = 9       # no contact within the allowed travel
    ILLEGAL = 10         # a transition not in the table was requested
    NOT_ON_TARGET = 11   # the positioning did not settle in time (e.g. the chorion is still intact)
    NOT_HOME = 12        # the move back ended more than 1 um from the start (0.3 s after its plan)
    PAST_TARGET = 13     # after the rupture, the stage beyond the target by more than the allowed margin
    INTACT = 14          # settled on target with the force still above the switching threshold: no tear


TRIPS = (Reason.FORCE_LIMIT, Reason.TRAVEL_LIMIT, Reason.SENSOR_FAULT, Reason.WATCHDOG, Reason.NO_RUPTURE,
         Reason.NO_CONTACT, Reason.ILLEGAL, Reason.NOT_ON_TARGET, Reason.PAST_TARGET, Reason.INTACT)

_LEGAL = [
    (Stage.APPROACH, Stage.PUNCTURE), (Stage.PUNCTURE, Stage.POSITIONING),
    (Stage.POSITIONING, Stage.EXIT), (Stage.EXIT, Stage.DONE),
    *[(s, Stage.RETRACT) for s in (Stage.APPROACH, Stage.PUNCTURE, Stage.POSITIONING, Stage.EXIT)],
    (Stage.RETRACT, Stage.TRIPPED),
]

TRANSITIONS = np.zeros((len(Stage), len(Stage)), dtype=np.float64)
"""``TRANSITIONS[a, b] == 1``: the supervisor may go from stage ``a`` to ``b``.

Examples
--------
>>> [Stage(b).name for b in np.flatnonzero(TRANSITIONS[Stage.PUNCTURE])]
['POSITIONING', 'RETRACT']
>>> bool(TRANSITIONS[Stage.DONE].any())  # done is final
False
"""
for _a, _b in _LEGAL:
    TRANSITIONS[_a, _b] = 1.0


def decode_events(ev: np.ndarray) -> list[dict]:
    """The transitions a run recorded: ``[{"t_s", "from", "to", "reason"}, ...]``."""
    n = int(ev[1])
    out = []
    for i in range(n):
        t, a, b, r = ev[2 + 4 * i: 6 + 4 * i]
        out.append({"t_s": float(t), "from": Stage(int(a)).name.lower(), "to": Stage(int(b)).name.lower(),
                    "reason": Reason(int(r)).name.lower()})
    return out
