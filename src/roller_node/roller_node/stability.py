"""Support-polygon rows of the control problem: the centre of mass stays over the feet.

The implementation is shared with the vertex agents of a linear-actuator truss:
:mod:`admm_node.support_polygon` (module docstring there: the barrier rows, the feet read from
the agreed estimate, one holder, module 0).
"""
from __future__ import annotations

from admm_node.support_polygon import support_polygon, support_rows

__all__ = ['support_polygon', 'support_rows']
