"""Joint temperature states, and a trial's refusal to start on a hot joint, the same for every robot that reports its
joints' temperatures (a NAO over NAOqi, the physics NAO).

NAOqi reports each joint motor's temperature and its state (0 regular, 1 hot, 2 very hot,
3 critically hot); from 'hot' on it lowers the joint's stiffness, and a walk started then
would meet joints weaker than the controller expects.
"""

from __future__ import annotations

import math

from nao_lab.errors import HotJointError

#: Joint temperature states as NAOqi reports them (ALMemory's ``.../Temperature/Sensor/Status``).
TEMPERATURE_STATE_NAMES: tuple[str, ...] = ("regular", "hot", "very hot", "critically hot")

#: The first temperature state that blocks a trial's start ("hot").
HOT_TEMPERATURE_STATE = 1


def temperature_state_name(state: int) -> str:
    """Human name of a temperature state ("regular", "hot", ...); out-of-range states say so."""
    if 0 <= state < len(TEMPERATURE_STATE_NAMES):
        return TEMPERATURE_STATE_NAMES[state]
    return f"unknown state {state}"


def refuse_hot_joints(temperatures_c: dict[str, float], states: dict[str, int]) -> None:
    """Refuse to start while a joint is 'hot' or worse.

    Args:
        temperatures_c: Joint temperatures by NAOqi name [deg C] (a joint may lack one).
        states: Joint temperature states by NAOqi name.

    Raises:
        HotJointError: Naming the hottest joint (and listing the others that are hot).
    """
    hot = sorted(
        ((s, temperatures_c.get(n, math.nan), n) for n, s in states.items() if s >= HOT_TEMPERATURE_STATE),
        reverse=True,
    )
    if not hot:
        return
    state, temperature_c, joint = hot[0]
    others = [n for _s, _t, n in hot[1:]]
    message = (
        f"joint {joint} is {temperature_state_name(state)} ({temperature_c:.0f} deg C, state {state}); "
        f"let the robot rest with stiffness off until it cools down before starting a trial"
    )
    if others:
        message += f" (also hot: {', '.join(others)})"
    raise HotJointError(message, joint=joint, state=state, temperature_c=None if math.isnan(temperature_c) else temperature_c)
