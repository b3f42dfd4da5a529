"""MuJoCo model (MJCF) of a truss or isoperimetric robot built from its robot file (pure, no rclpy).

The dynamic model of sec. 2.9, for both robot classes:

- **Vertices** are point masses: one body per vertex with three orthogonal slide joints whose
  positions are the vertex coordinates (joint ``ref`` = the initial position, so ``qpos`` *is*
  ``x``), and a sphere of radius ``vertex_radius`` carrying the vertex mass ``m_i`` (the robot
  file's lumped masses, sec. 2.9: half of each member's mass at each end unless the file gives
  them). Vertices collide with the ground only (not with each other, nor edges with anything).
- **Members** are spatial tendons between the vertex sites; their length is the edge length
  ``L_k = |p_j - p_i|``.
- **Drives**: every motor has its own slide joint, its motor coordinate ``q`` (``ref`` = its
  initial value, so ``qpos`` *is* ``q``; inertia ``drive_inertia``: rotor and gearing reflected
  to ``q``) and a force actuator on it. A fixed tendon per driven edge, ``F = A q`` with ``A =
  dL/dq``, and an equality constraint ``L_k - L_k(x0) = F_k - F_k(q0)`` tie the edges to the
  drives:

  - **linear actuators (LAR)**: ``A = I``, ``L_k = q_k``: the drive force acts along the edge
    on both end vertices (``M x_ddot = R(x)^T tau + C^T E + F_ext``, eq. 2.42, with the drive's
    inertia as the only difference);
  - **isoperimetric robots**: ``q`` = positions ``s`` of the active roller modules along their
    tubes, ``A = B_a^T``: ``L = B^T s + c`` (eq. 3.14 integrated). Summed over a tube this
    telescopes to ``sum_k L_k`` = tube length: tubes keep their length because every edge obeys
    the roller kinematics, not by a separate rule. Edges outside every tube are held at their
    initial length.

  The equalities are MuJoCo's soft constraints (time constant ``edge_timeconst``, critically
  damped): the compliance of the members, a fraction of a millimetre under the robot's weight.
  (A drive joint rather than a force directly on the edge tendon: MuJoCo's implicit integrators
  keep only the tree-sparse part of a tendon actuator's damping derivative, which for vertices on
  separate bodies acts like damping against the world; on a joint it is exact.)
- **Ground**: a plane at ``ground - vertex_radius`` (a resting vertex centre is at ``z =
  ground``), Coulomb friction ``friction`` (pyramidal cone, condim 3), gravity 9.81 m/s^2 in -z.
  Contacts are MuJoCo's soft contacts, critically damped (no bounce) with a 5 ms time constant,
  acting from ``CONTACT_MARGIN`` = 0.2 mm above the floor: under its weight a foot sinks some
  hundredths of a millimetre into the soft contact, so it rests just above the ground (a resting
  vertex is never below it, as the feasibility check of the ground requires).

Every actuator is a MuJoCo ``general`` actuator with gain ``kp`` and affine bias ``-kp q - kd
q_dot`` on its drive joint, force-limited at ``max_force``: with control ``u = q_ref + (kd
q_dot_ref + ki I) / kp`` its force is the PID of eq. 2.41, ``tau = kp e + kd e_dot + ki I`` with
``e = q_ref - q``; the proportional and damping terms are evaluated inside every physics step
(the damping implicitly, ``implicitfast`` integrator), the integral ``I`` by
:mod:`truss_sim.dynamics`.

Notation
--------
x          vertex positions, shape (n, 3)
m_i        vertex masses [kg], shape (n,)
s          module positions along their tubes [m]
q          motor coordinates: ``s`` of the active modules or the actuator lengths ``L`` [m]
A          dL/dq, shape (m, k): ``B_a^T`` (rollers) or the identity (linear actuators)
B, c       tube matrix and constant of ``L = B^T s + c`` (eq. 3.14, :mod:`truss_sim.layout`)
kp, kd     proportional [N/m] and derivative [N s/m] gains of eq. 2.41
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import mujoco
import numpy as np
from truss_kinematics.isoperimetric import module_positions
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import edge_lengths

from truss_sim.layout import MOTOR_ROLLER, MotorLayout

__all__ = ['ModelParams', 'TrussModel', 'build_mjcf', 'build_model', 'GRAVITY']

GRAVITY = 9.81
_MASS_FLOOR = 1e-3          # a vertex without mass still needs a little (fraction of the mean)
# ground contact: stiff (5 ms), critically damped, acting from 0.2 mm above the floor (the floor's
# margin; MuJoCo adds the two geoms' margins), so that a foot under a few times its static load
# rests just above the ground instead of in it
CONTACT_TIMECONST = 0.005
CONTACT_MARGIN = 2e-4
_CONTACT = f'solref="{CONTACT_TIMECONST} 1" margin="{CONTACT_MARGIN}"'


@dataclass(frozen=True)
class ModelParams:
    """Physical parameters of the MuJoCo model (module docstring).

    Attributes
    ----------
    timestep : float
        Physics time step [s].
    vertex_radius : float
        Radius of the vertex spheres that touch the ground [m].
    friction : float
        Coulomb friction coefficient vertex-ground.
    kp : float
        Proportional gain of every motor [N/m].
    kd : float
        Derivative gain of every motor [N s/m].
    max_force : float
        Force limit of every motor [N].
    drive_inertia : float
        Inertia of each drive reflected to its motor coordinate [kg].
    edge_timeconst : float
        Time constant of the edge-length constraints [s].
    """

    timestep: float = 0.001
    vertex_radius: float = 0.05
    friction: float = 0.8
    kp: float = 50000.0
    kd: float = 5000.0
    max_force: float = 1000.0
    drive_inertia: float = 1.0
    edge_timeconst: float = 0.002

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                    or v <= 0.0):
                raise ValueError(f'ModelParams.{f.name}: must be a positive finite number, '
                                 f'got {v!r}')
        if self.edge_timeconst < 2.0 * self.timestep:
            raise ValueError(f'ModelParams.edge_timeconst: must be at least twice the timestep '
                             f'({2.0 * self.timestep:g} s), got {self.edge_timeconst!r}')


@dataclass(frozen=True)
class TrussModel:
    """A compiled model and the indices that map it to the robot.

    Attributes
    ----------
    model : mujoco.MjModel
    xml : str
        The MJCF it was compiled from.
    vertex_qpos : ndarray of int, shape (n, 3)
        ``qpos`` address of each vertex coordinate (``qpos[vertex_qpos] = x``).
    vertex_dof : ndarray of int, shape (n, 3)
        ``qvel`` address of each vertex coordinate.
    motor_qpos : ndarray of int, shape (k,)
        ``qpos`` address of each motor coordinate ``q`` (drive joint).
    motor_dof : ndarray of int, shape (k,)
        ``qvel`` address of each drive joint.
    masses : ndarray, shape (n,)
        Vertex masses in the model [kg].
    ground : float
        Height of a resting vertex centre [m] (the floor plane is ``vertex_radius`` lower).
    """

    model: mujoco.MjModel
    xml: str
    vertex_qpos: np.ndarray
    vertex_dof: np.ndarray
    motor_qpos: np.ndarray
    motor_dof: np.ndarray
    masses: np.ndarray
    ground: float


def _f(v: float) -> str:
    return f'{float(v):.17g}'


def build_mjcf(robot: Robot, x: np.ndarray, masses: np.ndarray, params: ModelParams,
               ground: float = 0.0, q0: np.ndarray | None = None) -> str:
    """MJCF text of ``robot`` standing in shape ``x`` (module docstring).

    Parameters
    ----------
    robot : truss_kinematics.model.Robot
        A 3D robot.
    x : ndarray, shape (n, 3)
        Initial vertex positions (the joints' reference positions) [m].
    masses : ndarray, shape (n,)
        Vertex masses [kg], non-negative with a positive sum.
    params : ModelParams
    ground : float
        Height of a resting vertex centre [m].
    q0 : ndarray, shape (k,), optional
        Initial motor positions (module positions ``s`` of the active modules, or actuator
        lengths); default from ``x``.

    Returns
    -------
    str
    """
    if robot.dim != 3:
        raise ValueError(f'{robot.source}: dim: the MuJoCo model needs a 3D robot, '
                         f'{robot.name!r} is {robot.dim}D')
    x = np.asarray(x, dtype=float)
    masses = np.asarray(masses, dtype=float)
    if x.shape != (robot.n, 3) or not np.all(np.isfinite(x)):
        raise ValueError(f'x: expected finite positions of shape ({robot.n}, 3), got {x.shape}')
    if masses.shape != (robot.n,) or np.any(masses < 0.0) or not masses.sum() > 0.0:
        raise ValueError(f'masses: expected {robot.n} non-negative masses with a positive sum')
    masses = np.maximum(masses, _MASS_FLOOR * masses.mean())
    layout = MotorLayout(robot)
    p = params
    r = p.vertex_radius
    kp, kd, fmax = p.kp, p.kd, p.max_force
    out = [f'<mujoco model="{robot.name}">',
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option timestep="{_f(p.timestep)}" integrator="implicitfast" '
           f'gravity="0 0 {-GRAVITY}" solver="Newton" iterations="50" tolerance="1e-10"/>',
           '  <worldbody>',
           f'    <geom name="floor" type="plane" size="0 0 1" pos="0 0 {_f(ground - r)}" '
           f'contype="0" conaffinity="1" condim="3" friction="{_f(p.friction)} 0 0" '
           f'{_CONTACT}/>']
    for i in range(robot.n):
        out.append(f'    <body name="v{i}" pos="{_f(x[i, 0])} {_f(x[i, 1])} {_f(x[i, 2])}">')
        for j, axis in enumerate(('1 0 0', '0 1 0', '0 0 1')):
            out.append(f'      <joint name="v{i}_{"xyz"[j]}" type="slide" axis="{axis}" '
                       f'ref="{_f(x[i, j])}"/>')
        out.append(f'      <geom name="v{i}" type="sphere" size="{_f(r)}" mass="{_f(masses[i])}" '
                   f'contype="1" conaffinity="0" condim="3" friction="{_f(p.friction)} 0 0" '
                   f'solref="{CONTACT_TIMECONST} 1"/>')
        out.append(f'      <site name="p{i}"/>')
        out.append('    </body>')
    iso = layout.motor_kind == MOTOR_ROLLER
    if q0 is None:
        q0 = (module_positions(robot, x)[layout.active] if iso
              else edge_lengths(x, layout.edges))
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (len(layout.motor_ids),) or not np.all(np.isfinite(q0)):
        raise ValueError(f'q0: expected {len(layout.motor_ids)} finite motor positions')
    for k, mid in enumerate(layout.motor_ids):
        out.append(f'    <body name="drive{mid}">')
        out.append(f'      <joint name="q{mid}" type="slide" axis="1 0 0" ref="{_f(q0[k])}" '
                   f'armature="{_f(p.drive_inertia)}"/>')
        out.append('      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>')
        out.append('    </body>')
    out.append('  </worldbody>')
    out.append('  <tendon>')
    for k, (a, b) in enumerate(layout.edges):
        out.append(f'    <spatial name="e{k}"><site site="p{a}"/><site site="p{b}"/></spatial>')
    # A: dL/dq, (m, k): B_a^T for rollers (eq. 3.14), the identity for linear actuators
    A = layout.B[layout.active].T if iso else np.eye(robot.m)
    driven = np.any(A != 0.0, axis=1)
    for k in np.flatnonzero(driven):
        terms = ''.join(f'<joint joint="q{layout.motor_ids[i]}" coef="{_f(A[k, i])}"/>'
                        for i in np.flatnonzero(A[k]))
        out.append(f'    <fixed name="f{k}">{terms}</fixed>')
    out.append('  </tendon>')
    out.append('  <equality>')
    sol = f'solref="{_f(p.edge_timeconst)} 1" solimp="0.99 0.999 0.001 0.5 2"'
    for k in range(robot.m):
        if driven[k]:
            out.append(f'    <tendon tendon1="e{k}" tendon2="f{k}" polycoef="0 1 0 0 0" '
                       f'{sol}/>')
        else:
            out.append(f'    <tendon tendon1="e{k}" {sol}/>')
    out.append('  </equality>')
    out.append('  <actuator>')
    gains = (f'gaintype="fixed" gainprm="{_f(kp)}" biastype="affine" '
             f'biasprm="0 {_f(-kp)} {_f(-kd)}" forcelimited="true" '
             f'forcerange="{_f(-fmax)} {_f(fmax)}"')
    for mid in layout.motor_ids:
        out.append(f'    <general name="m{mid}" joint="q{mid}" {gains}/>')
    out.append('  </actuator>')
    out.append('</mujoco>')
    return '\n'.join(out) + '\n'


def build_model(robot: Robot, x: np.ndarray, masses: np.ndarray, params: ModelParams,
                ground: float = 0.0, q0: np.ndarray | None = None) -> TrussModel:
    """Compile :func:`build_mjcf` and index it (same parameters).

    Returns
    -------
    TrussModel
    """
    xml = build_mjcf(robot, x, masses, params, ground, q0)
    model = mujoco.MjModel.from_xml_string(xml)
    vq = np.array([[model.jnt_qposadr[model.joint(f'v{i}_{c}').id] for c in 'xyz']
                   for i in range(robot.n)], dtype=int)
    vd = np.array([[model.jnt_dofadr[model.joint(f'v{i}_{c}').id] for c in 'xyz']
                   for i in range(robot.n)], dtype=int)
    layout = MotorLayout(robot)
    mq = np.array([model.jnt_qposadr[model.joint(f'q{mid}').id] for mid in layout.motor_ids],
                  dtype=int)
    md = np.array([model.jnt_dofadr[model.joint(f'q{mid}').id] for mid in layout.motor_ids],
                  dtype=int)
    m = np.array([model.body_mass[model.body(f'v{i}').id] for i in range(robot.n)])
    return TrussModel(model=model, xml=xml, vertex_qpos=vq, vertex_dof=vd, motor_qpos=mq,
                      motor_dof=md,
                      masses=m, ground=float(ground))

