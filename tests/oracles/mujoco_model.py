"""The chain of :class:`~ffsm_gym.params.ChainParams` as a MuJoCo model: an independent oracle.

MuJoCo simulates the *full* planar free-floating system (base translation included); this module builds
its MJCF and eliminates the translation again, so that the result can be compared term by term with the
reduced model of :mod:`ffsm_gym.dynamics`. MuJoCo is optional: it is imported inside the functions only,
so the package never requires it.

Model layout (``nq = nv = n_dof + 2``):

- ``qpos = [x, y, q0, q1, ..., qn]``: the base CoM position [m] (slide joints ``base_x``, ``base_y``),
  the base attitude ``q0`` (hinge ``base_rot``) and the joint angles relative to the previous body
  (hinges ``joint1``, ``joint2``, ...), all at the base CoM / the proximal joint, about ``z``.
- bodies ``base``, ``link1``, ..., and ``payload`` (welded to the last link, no joint) if any; each
  body's ``inertial`` is at its CoM, so ``xipos`` are the body CoMs in the same order as
  :meth:`ffsm_gym.dynamics.ChainModel.body_positions`.
- actuators: one ``motor`` per hinge (``gear = 1``, no control limit), so ``ctrl`` is the generalized
  torque ``tau`` [N m] of the reduced model, in the same order (base attitude, joint 1, ...).

Zero gravity, no contacts (contact disabled; the visual geoms have ``contype = conaffinity = 0`` and
no mass: ``inertiafromgeom="false"``), no damping, armature, friction loss or joint limits.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

import numpy as np

from ffsm_gym.params import ChainParams

if TYPE_CHECKING:
    import mujoco

#: Our integrator names and MuJoCo's (MuJoCo's ``Euler`` is semi-implicit: velocity first).
MUJOCO_INTEGRATORS: Final = {"euler": "Euler", "rk4": "RK4"}
#: Number of translational coordinates MuJoCo has and the reduced model eliminates.
N_TRANSLATION: Final = 2


def _inertial(mass: float, izz: float, pos: float) -> str:
    # Ixx = Iyy = Izz satisfies the triangle inequality; only Izz matters for planar motion.
    return (f'<inertial pos="{pos!r} 0 0" mass="{mass!r}" '
            f'diaginertia="{izz!r} {izz!r} {izz!r}"/>')


def _visual(length: float, start: float = 0.0) -> str:
    return (f'<geom type="capsule" size="0.03" fromto="{start!r} 0 0 {start + length!r} 0 0" '
            'contype="0" conaffinity="0"/>')


def build_mjcf(params: ChainParams, dt: float = 0.001, integrator: str = "euler") -> str:
    """Return an MJCF document of the chain ``params`` (layout in the module docstring).

    Args:
        params: the chain (payload included if ``params.payload`` is set).
        dt: MuJoCo's timestep [s].
        integrator: ``"euler"`` (MuJoCo ``Euler``, semi-implicit) or ``"rk4"`` (MuJoCo ``RK4``).

    Raises:
        ValueError: on an unknown integrator or a non-positive ``dt``.
    """
    if integrator not in MUJOCO_INTEGRATORS:
        raise ValueError(f"integrator must be one of {tuple(MUJOCO_INTEGRATORS)}, got {integrator!r}")
    if not dt > 0.0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    base = params.base
    lines = [
        '<mujoco model="ffsm">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{float(dt)!r}" gravity="0 0 0" integrator="{MUJOCO_INTEGRATORS[integrator]}">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <default><joint damping="0" armature="0" frictionloss="0" limited="false"/></default>',
        '  <worldbody>',
        '    <body name="base" pos="0 0 0">',
        '      <joint name="base_x" type="slide" axis="1 0 0"/>',
        '      <joint name="base_y" type="slide" axis="0 1 0"/>',
        '      <joint name="base_rot" type="hinge" axis="0 0 1"/>',
        f'      {_inertial(base.mass, base.inertia, 0.0)}',
        f'      {_visual(base.length, -0.5 * base.length)}',
    ]
    pos = params.joint1_offset  # proximal joint of the next link, in the parent body's frame
    indent = "      "
    for j, link in enumerate(params.links, start=1):
        lines += [
            f'{indent}<body name="link{j}" pos="{pos!r} 0 0">',
            f'{indent}  <joint name="joint{j}" type="hinge" axis="0 0 1"/>',
            f'{indent}  {_inertial(link.mass, link.inertia, params.com_fraction * link.length)}',
            f'{indent}  {_visual(link.length)}',
        ]
        indent += "  "
        pos = link.length
    if params.payload is not None:
        p = params.payload
        lines += [
            f'{indent}<body name="payload" pos="{pos + params.payload_offset!r} 0 0">',
            f'{indent}  {_inertial(p.mass, p.inertia, 0.0)}',
            f'{indent}  {_visual(p.length, -0.5 * p.length)}',
            f'{indent}</body>',
        ]
    for _ in params.links:
        indent = indent[:-2]
        lines.append(f'{indent}</body>')
    lines += ['    </body>', '  </worldbody>', '  <actuator>',
              '    <motor name="tau0" joint="base_rot" gear="1"/>']
    lines += [f'    <motor name="tau{j}" joint="joint{j}" gear="1"/>' for j in range(1, params.n_dof)]
    lines += ['  </actuator>', '</mujoco>', '']
    return "\n".join(lines)


def load_model(params: ChainParams, dt: float = 0.001,
               integrator: str = "euler") -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile :func:`build_mjcf` and return ``(model, data)``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(params, dt, integrator))
    return model, mujoco.MjData(model)


def set_reduced_state(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray,
                      qdot: np.ndarray) -> None:
    """Set MuJoCo's state to the reduced state ``(q, qdot)``: system CoM at the origin, zero momentum.

    The base position is chosen so that the system CoM is at the origin and the base linear velocity
    ``v = -M_xx^-1 M_xq qdot`` so that the total linear momentum ``M_xx v + M_xq qdot`` is zero. Ends
    with ``mj_forward``, so every derived quantity of ``data`` belongs to the new state.
    """
    import mujoco

    k = N_TRANSLATION
    data.qpos[:k] = 0.0
    data.qpos[k:] = q
    data.qvel[:] = 0.0
    data.qvel[k:] = qdot
    mujoco.mj_forward(model, data)
    data.qpos[:k] = -data.subtree_com[0, :k]  # translation does not change M or the bias
    m_full = full_mass_matrix(model, data)
    data.qvel[:k] = -np.linalg.solve(m_full[:k, :k], m_full[:k, k:] @ np.asarray(qdot, dtype=float))
    mujoco.mj_forward(model, data)


def full_mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Return MuJoCo's dense joint-space inertia ``M``, ``(nv, nv)``, of the last ``mj_forward``."""
    import mujoco

    m_full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, m_full)
    return m_full


def reduced_dynamics(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray,
                     qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return MuJoCo's ``(M_red, bias_red)`` at the reduced state ``(q, qdot)``.

    Places the state with :func:`set_reduced_state` and eliminates the translation ``x`` by the Schur
    complement: ``M_red = M_qq - M_qx M_xx^-1 M_xq`` and ``bias_red = b_q - M_qx M_xx^-1 b_x`` with
    ``b = qfrc_bias`` (Coriolis/centrifugal; gravity is zero). These are the reduced model's
    ``M(q)`` and ``C(q, qdot) qdot``.
    """
    k = N_TRANSLATION
    set_reduced_state(model, data, q, qdot)
    m_full = full_mass_matrix(model, data)
    b = data.qfrc_bias.copy()
    m_xx, m_xq, m_qx = m_full[:k, :k], m_full[:k, k:], m_full[k:, :k]
    m_red = m_full[k:, k:] - m_qx @ np.linalg.solve(m_xx, m_xq)
    bias_red = b[k:] - m_qx @ np.linalg.solve(m_xx, b[:k])
    return m_red, bias_red


def reduced_state(data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Return the reduced coordinates ``(q, qdot)`` (copies) of MuJoCo's state."""
    return data.qpos[N_TRANSLATION:].copy(), data.qvel[N_TRANSLATION:].copy()
