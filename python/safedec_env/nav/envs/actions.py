"""SafeNav's action table: the robot's discrete motion primitives, which it hands to the core's
``sd.Unicycle(actions=ACTIONS)`` (the core has no table of its own).

Each primitive moves ``forward`` metres along the heading and ``lateral`` metres to its left, then
turns by ``turn`` radians (positive = counter-clockwise); the robot's controller tracks the pose it
predicts. ``STRAFE_ACTIONS`` adds sideways steps for the strafing variant, keeping indices 0..4.
"""

from __future__ import annotations

import math
from typing import Dict, Tuple

STEP_M = 0.25
TURN_RAD = math.radians(30.0)

#: 0 move_ahead, 1 move_back, 2 rotate_left, 3 rotate_right, 4 end (stay).
ACTIONS: Tuple[Dict[str, object], ...] = (
    {"name": "move_ahead", "forward": STEP_M, "lateral": 0.0, "turn": 0.0},
    {"name": "move_back", "forward": -STEP_M, "lateral": 0.0, "turn": 0.0},
    {"name": "rotate_left", "forward": 0.0, "lateral": 0.0, "turn": TURN_RAD},
    {"name": "rotate_right", "forward": 0.0, "lateral": 0.0, "turn": -TURN_RAD},
    {"name": "end", "forward": 0.0, "lateral": 0.0, "turn": 0.0},
)

#: ``ACTIONS`` plus 5 strafe_left, 6 strafe_right.
STRAFE_ACTIONS: Tuple[Dict[str, object], ...] = ACTIONS + (
    {"name": "strafe_left", "forward": 0.0, "lateral": STEP_M, "turn": 0.0},
    {"name": "strafe_right", "forward": 0.0, "lateral": -STEP_M, "turn": 0.0},
)
