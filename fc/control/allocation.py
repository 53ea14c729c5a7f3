"""Control allocation for a quadrotor: the paper's virtual inputs -> four motor commands in 0..1, as PX4 does it.

PX4's control_allocator for a multirotor (``ActuatorEffectivenessRotors`` with the ``CA_ROTORn_PX/PY/KM``
geometry parameters, ``ControlAllocationSequentialDesaturation`` with MC_AIRMODE = 0), in the paper's frame:

- **Effectiveness** (``sitl_common.rotors``: the plant's rotor model uses the same matrix). Rotor i at
  (``px_i``, ``py_i``) (m, body FRD: x forward, y right, PX4's parameters) spinning
  with moment ratio ``km_i`` (m; > 0 counter-clockwise seen from above, PX4's sign) makes, at the command
  ``m_i`` in [0, 1], the thrust ``T_i = m_i T_max`` along body up, the roll moment ``-py_i T_i``, the FRD pitch
  moment ``px_i T_i`` and the FRD yaw moment ``km_i T_i`` (PX4: ``moment = ct (p x axis) - ct km axis`` with
  axis = (0, 0, -1)). The paper's virtual inputs are in FLU (roll about x forward, pitch about y left, yaw
  about z up), so pitch and yaw change sign: column i of ``B`` (virtual input per unit command) is
  ``T_max (1 / m, -py_i / Ix, -px_i / Iy, -km_i / Iz)``, and ``u = B m`` (U1 in m/s^2, U2..U4 in rad/s^2).
  PX4 quad X (``4001_quad_x``): rotor 0 front right (+, +, +km), 1 rear left (-, -, +km), 2 front left
  (+, -, -km), 3 rear right (-, +, -km).
- **Mix.** ``M = B^-1`` (PX4 takes the pseudo-inverse; the quad's B is square and invertible). Its columns are
  the directions in command space that change one virtual input alone.
- **Saturation** (``mixAirmodeDisabled``, then ``mixYaw``): mix thrust, roll and pitch; reduce the thrust only
  (never raise it) to bring the commands into [0, 1]; then reduce roll, then pitch; add yaw and trade yaw alone
  against the limits (the upper limit raised by 15 % of the range, PX4's MINIMUM_YAW_MARGIN, so some yaw stays at
  full thrust); reduce the thrust only, again; clip to [0, 1]. Each desaturation is PX4's
  ``desaturateActuators``: the gain along the direction that brings the most saturated commands back, applied,
  then half the gain that remains. Roll and pitch are kept over yaw, and thrust is given up to keep attitude.
- **Achieved.** ``u_achieved = B m`` of the clipped commands: what the vehicle gets if the rotors deliver them;
  the difference from the demand is the unallocatable remainder.

Plain float math over small arrays (``register_jitable`` in ``fc.control.kernel``, which compiles it into the
cascade's tick). PX4 computes in float32, this in float64.
"""

from __future__ import annotations

from sitl_common.rotors import effectiveness, quad_x_geometry

__all__ = ["YAW_MARGIN", "achieved", "allocate", "desaturate", "desaturation_gain", "effectiveness",
           "quad_x_geometry"]

#: PX4's MINIMUM_YAW_MARGIN: the yaw desaturation may use commands up to 1 + this fraction of the range.
YAW_MARGIN = 0.15
_EPS = 1.1920929e-07  # PX4's FLT_EPSILON: a direction component below it cannot desaturate that command


def desaturation_gain(v, m, upper):
    """PX4's ``computeDesaturationGain`` with the limits [0, ``upper``]: the sum of the most negative and the
    most positive gain k, over the commands outside the limits, that would put each on its limit along ``v``."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        if abs(v[i]) < _EPS:
            continue
        if m[i] < 0.0:
            k = -m[i] / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if m[i] > upper:
            k = (upper - m[i]) / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


def desaturate(m, v, increase_only, upper):
    """PX4's ``desaturateActuators`` on ``m`` in place along ``v`` (limits [0, ``upper``]): the gain, then half
    the remaining one; with ``increase_only`` nothing if the first gain is negative."""
    gain = desaturation_gain(v, m, upper)
    if increase_only and gain < 0.0:
        return
    for i in range(4):
        m[i] += gain * v[i]
    gain = 0.5 * desaturation_gain(v, m, upper)
    for i in range(4):
        m[i] += gain * v[i]


def allocate(mix, u, m, v):
    """Commands ``m`` (4, in [0, 1]) for the virtual inputs ``u`` (U1..U4) with the mix ``M = B^-1`` (flat,
    row-major: ``mix[4 i + j]``);
    ``v`` is a 4-element scratch array. PX4's sequential desaturation, airmode off (see the module)."""
    for i in range(4):
        m[i] = mix[4 * i] * u[0] + mix[4 * i + 1] * u[1] + mix[4 * i + 2] * u[2]
    for i in range(4):
        v[i] = -mix[4 * i]  # PX4's thrust_z direction (thrust along -z): a positive gain lowers the thrust
    desaturate(m, v, True, 1.0)
    for i in range(4):
        v[i] = mix[4 * i + 1]
    desaturate(m, v, False, 1.0)
    for i in range(4):
        v[i] = mix[4 * i + 2]
    desaturate(m, v, False, 1.0)
    for i in range(4):
        m[i] += mix[4 * i + 3] * u[3]
        v[i] = mix[4 * i + 3]
    desaturate(m, v, False, 1.0 + YAW_MARGIN)
    for i in range(4):
        v[i] = -mix[4 * i]
    desaturate(m, v, True, 1.0)
    for i in range(4):
        m[i] = 0.0 if m[i] < 0.0 else (1.0 if m[i] > 1.0 else m[i])


def achieved(b, m, j):
    """Virtual input ``j`` that the commands ``m`` deliver: ``(B m)[j]`` (``b`` flat, row-major)."""
    r = 4 * j
    return b[r] * m[0] + b[r + 1] * m[1] + b[r + 2] * m[2] + b[r + 3] * m[3]
