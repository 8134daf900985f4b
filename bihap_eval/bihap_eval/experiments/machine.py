"""How fast this machine is right now: a fixed CPU benchmark recorded beside every experiment.

The lockstep experiments report a rate (steps/s) whose bars (issue 18: policy tracking
>= 250, the game >= 100) are absolute, but a shared 2-core machine changes speed by 30 % and
more from minute to minute (session 15: the same benchmark gave 487.7 and 701.1 steps/s two
minutes apart; session 16: 1020.8). :func:`machine_reference` steps the simulation core
(:class:`bihap_sim.hand_sim.HandSim`: MuJoCo, 20 substeps a control step, the observation;
no ROS, one thread) a fixed number of times with a zero action and returns its rate, so a
reader can tell a slow machine from slow code: the experiment CLI records it before and after
every run (``provenance.machine``) and the report prints it beside the rate.
"""
from __future__ import annotations

import time

#: Control steps of one measurement (~0.2-0.4 s on the 2-core CI machine)
REFERENCE_STEPS = 200


def machine_reference(steps: int = REFERENCE_STEPS) -> dict[str, float | int | str]:
    """The simulation core's rate now: ``{"core_steps_per_s", "steps", "at"}``
    (:func:`bihap_sim.hand_sim.core_rate`; ``at``: local time). Raises ``ValueError`` for
    ``steps < 1``."""
    from bihap_sim.hand_sim import core_rate  # noqa: PLC0415 - lazy: MuJoCo only when measured

    rate = core_rate(steps)
    return {"core_steps_per_s": round(rate, 1), "steps": int(steps), "at": time.strftime("%Y-%m-%d %H:%M:%S")}
