"""A roller module's settings from its parameters, and the control mode of each cycle (pure).

The node (:mod:`roller_node.roller_node`) and the replay of recorded cycles
(:mod:`roller_node.replay`) build the module agent's settings from one parameter mapping here, so a
replay runs the node's own settings.

Each cycle runs one of four control modes (:class:`ControlModes`), picked at its start from what
the module holds (:meth:`ControlModes.select`):

=========  =======================================================  ===========================
mode       when                                                     support-polygon rows
=========  =======================================================  ===========================
normal     no gait reference, no task that may tip                  every support edge
tipping    a planner task that may tip the robot (a greedy step)    none
tracking   a gait reference, not finished or not rolled yet         the edges the reference
                                                                    does not carry the COM to
holding    a finished schedule, the robot on its final feet         every support edge
=========  =======================================================  ===========================

Tracking and holding use ``w_edge_tracking`` in place of ``w_edge`` (eq. 4.23 with a reference:
``w_edge_tracking ||R x_dot||^2 + ||x_dot - x_dot_ref||^2``). A finished schedule holds its final
shape: nothing is left to tip for, so the centre of mass is kept over the feet as without a gait
(tracking the final knot of a greedy horizon, which ends at a tipping edge, rolled the 36-module
robot back and forth). Every mode's barrier rate is lowered for a collective whose motions stay
applied longer than a period (:func:`admm_node.safe_scale.hold_gamma`, :meth:`ControlModes.slowed`).

Notation
--------
p          parameter mapping (name -> value), the node's ``PARAMS`` names
gamma      barrier rate [1/s] (eq. 4.30)
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

from admm_node.consensus import AdmmParams
from admm_node.safe_scale import hold_gamma

from .agent import AgentSettings
from .control_problem import ControlSettings

__all__ = ['base_control', 'agent_settings', 'ControlModes']


def base_control(p: Mapping[str, object]) -> ControlSettings:
    """The control settings of the parameters ``p`` before a mode is picked: ``w_edge``,
    ``w_track``, ``barrier_gamma``, ``buffer_rigidity``."""
    return ControlSettings(w_edge=float(p['w_edge']), w_track=float(p['w_track']),
                           gamma=float(p['barrier_gamma']),
                           buffer_rigidity=float(p['buffer_rigidity']))


def agent_settings(p: Mapping[str, object]) -> AgentSettings:
    """The module agent's settings (:class:`roller_node.agent.AgentSettings`) for the parameters
    ``p``; the control settings are :func:`base_control` until a cycle picks its mode."""
    return AgentSettings(
        est_iterations=int(p['est_iterations']), ctrl_iterations=int(p['ctrl_iterations']),
        est=AdmmParams(alpha_p=float(p['est_alpha_p']), alpha_r=float(p['est_alpha_r'])),
        ctrl=AdmmParams(alpha_p=float(p['ctrl_alpha_p']), alpha_r=float(p['ctrl_alpha_r'])),
        control=base_control(p), agreement=bool(p['agreement']),
        agreement_method=str(p['agreement_method']),
        speed_limit=float(p['speed_margin']) * float(p['max_speed']),
        vertex_speed_limit=float(p['max_vertex_speed']),
        safety_filter=bool(p['safety_filter']),
        filter_gamma=float(p['barrier_gamma']),
        residual_stop=float(p['residual_stop']),
        estimate_method=str(p['estimate_method']))


@dataclass
class ControlModes:
    """The four control modes of a module (module docstring) and their slowed copies.

    Attributes
    ----------
    normal, tipping, tracking, holding : ControlSettings
    """

    normal: ControlSettings
    tipping: ControlSettings
    tracking: ControlSettings
    holding: ControlSettings
    _slow: dict = field(default_factory=dict, repr=False)   # (mode id, gamma) -> settings

    @classmethod
    def from_params(cls, p: Mapping[str, object]) -> ControlModes:
        """The modes of the parameters ``p`` (``w_edge_tracking`` for tracking and holding)."""
        base = base_control(p)
        tracking = replace(base, w_edge=float(p['w_edge_tracking']), support=True,
                           support_follows_reference=True)
        return cls(normal=replace(base, support=True), tipping=base, tracking=tracking,
                   holding=replace(tracking, support_follows_reference=False))

    def select(self, *, reference: bool, finished: bool, tipping_task: bool) -> ControlSettings:
        """The mode of a cycle.

        Parameters
        ----------
        reference : bool
            The module tracks a gait reference this cycle.
        finished : bool
            That schedule is finished and the robot stands on its final feet
            (:meth:`roller_node.commands.CommandState.gait_rolled`).
        tipping_task : bool
            Without a reference: the module holds a planner task that may tip the robot.
        """
        if reference:
            return self.holding if finished else self.tracking
        return self.tipping if tipping_task else self.normal

    def slowed(self, ctrl: ControlSettings, intervals: Iterable[float]) -> ControlSettings:
        """``ctrl`` with the barrier rate for motions held as long as the recent cycle
        ``intervals`` [s] (:func:`admm_node.safe_scale.hold_gamma`: a slow collective
        approaches its limits slower); ``ctrl`` itself when the rate is unchanged. The same
        object for the same mode and rate, so the agent rebuilds its problem only on a change."""
        gamma = hold_gamma(ctrl.gamma, intervals)
        if gamma == ctrl.gamma:
            return ctrl
        key = (id(ctrl), gamma)
        slow = self._slow.get(key)
        if slow is None:
            slow = self._slow[key] = replace(ctrl, gamma=gamma)
        return slow
