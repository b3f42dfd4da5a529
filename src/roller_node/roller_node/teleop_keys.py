"""Key bindings of the keyboard teleop (pure: no rclpy), in the spirit of teleop_twist_keyboard.

The teleop drives one module's vertex with a world-frame velocity; the Twist's linear part is the
vertex velocity [m/s] (angular is always 0).

====  ===========================  ====  ===========================
key   action                       key   action
====  ===========================  ====  ===========================
i     +x                           ,     -x
j     +y                           l     -y
t     +z                           b     -z
k     stop (zero velocity)         SPC   stop
q     speed x 1.1                  z     speed / 1.1
====  ===========================  ====  ===========================

Any other key stops as well; Ctrl-C quits (and publishes one zero Twist).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ['MOVE_BINDINGS', 'SPEED_BINDINGS', 'TeleopState', 'HELP']

MOVE_BINDINGS: dict[str, tuple[float, float, float]] = {
    'i': (1.0, 0.0, 0.0), ',': (-1.0, 0.0, 0.0),
    'j': (0.0, 1.0, 0.0), 'l': (0.0, -1.0, 0.0),
    't': (0.0, 0.0, 1.0), 'b': (0.0, 0.0, -1.0),
}
SPEED_BINDINGS: dict[str, float] = {'q': 1.1, 'z': 1.0 / 1.1}
STOP_KEYS = ('k', ' ')

HELP = """\
Drive one roller module's vertex (world frame, m/s) on /module_<i>/cmd_vel
---------------------------------------------------------------
   i : +x      , : -x
   j : +y      l : -y
   t : +z      b : -z
   k / space : stop            (any other key stops too)
   q / z : speed x1.1 / /1.1   (capped at max_speed)
CTRL-C to quit
"""


@dataclass
class TeleopState:
    """Current command of the keyboard teleop.

    Attributes
    ----------
    speed : float
        Speed used for a move key [m/s].
    max_speed : float
        Cap of ``speed`` [m/s] (the module rejects faster commands).
    direction : tuple of 3 float
        Unit direction of the current command (zero when stopped).
    """

    speed: float = 0.05
    max_speed: float = 0.1
    direction: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (0.0 < self.speed <= self.max_speed):
            raise ValueError(f'TeleopState.speed: must be in (0, max_speed={self.max_speed}], '
                             f'got {self.speed!r}')

    def key(self, k: str) -> bool:
        """Apply one key press. Returns True when the command changed."""
        before = (self.speed, self.direction)
        if k in MOVE_BINDINGS:
            self.direction = MOVE_BINDINGS[k]
        elif k in SPEED_BINDINGS:
            self.speed = min(self.speed * SPEED_BINDINGS[k], self.max_speed)
        else:
            self.direction = (0.0, 0.0, 0.0)
        return (self.speed, self.direction) != before

    @property
    def linear(self) -> tuple[float, float, float]:
        """The linear part of the Twist to publish [m/s]."""
        return tuple(self.speed * d for d in self.direction)  # type: ignore[return-value]
