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
           "inside_limits", "quad_x_geometry"]

#: PX4's MINIMUM_YAW_MARGIN: the yaw desaturation may use commands up to 1 + this fraction of the range.
YAW_MARGIN = 0.15
_EPS = 1.1920929e-07  # PX4's FLT_EPSILON: a direction component below it cannot desaturate that command


def desaturation_gain(v, m, upper):
    """PX4's ``computeDesaturationGain`` with the limits [0, ``upper``]: the sum of the most negative and the
    most positive gain k, over the commands ``m`` outside the limits, that would put each on its limit along
    ``v`` (both 4-tuples)."""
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
    """PX4's ``desaturateActuators``: ``m`` moved along ``v`` (limits [0, ``upper``]) by the gain, then by half
    the gain that remains; with ``increase_only`` unchanged if the first gain is negative. Returns the new 4-tuple."""
    gain = desaturation_gain(v, m, upper)
    if increase_only and gain < 0.0:
        return m
    m = (m[0] + gain * v[0], m[1] + gain * v[1], m[2] + gain * v[2], m[3] + gain * v[3])
    gain = 0.5 * desaturation_gain(v, m, upper)
    return (m[0] + gain * v[0], m[1] + gain * v[1], m[2] + gain * v[2], m[3] + gain * v[3])


def inside_limits(m, upper):
    """Every command of the 4-tuple ``m`` within [0, ``upper``]."""
    return 0.0 <= m[0] <= upper and 0.0 <= m[1] <= upper and 0.0 <= m[2] <= upper and 0.0 <= m[3] <= upper


def allocate(mix, u0, u1, u2, u3):
    """The four commands (in [0, 1]) for the virtual inputs U1..U4 with the mix ``M = B^-1`` (flat, row-major:
    ``mix[4 i + j]``). PX4's sequential desaturation, airmode off (see the module)."""
    thrust = (mix[0], mix[4], mix[8], mix[12])
    roll = (mix[1], mix[5], mix[9], mix[13])
    pitch = (mix[2], mix[6], mix[10], mix[14])
    yaw = (mix[3], mix[7], mix[11], mix[15])
    m = (thrust[0] * u0 + roll[0] * u1 + pitch[0] * u2, thrust[1] * u0 + roll[1] * u1 + pitch[1] * u2,
         thrust[2] * u0 + roll[2] * u1 + pitch[2] * u2, thrust[3] * u0 + roll[3] * u1 + pitch[3] * u2)
    with_yaw = (m[0] + yaw[0] * u3, m[1] + yaw[1] * u3, m[2] + yaw[2] * u3, m[3] + yaw[3] * u3)
    if inside_limits(m, 1.0) and inside_limits(with_yaw, 1.0):
        return with_yaw  # every desaturation gain below would be zero: the same commands, without the passes
    down = (-thrust[0], -thrust[1], -thrust[2], -thrust[3])  # PX4's thrust_z (along -z): a positive gain lowers it
    m = desaturate(m, down, True, 1.0)
    m = desaturate(m, roll, False, 1.0)
    m = desaturate(m, pitch, False, 1.0)
    m = (m[0] + yaw[0] * u3, m[1] + yaw[1] * u3, m[2] + yaw[2] * u3, m[3] + yaw[3] * u3)
    m = desaturate(m, yaw, False, 1.0 + YAW_MARGIN)
    m = desaturate(m, down, True, 1.0)
    return (min(max(m[0], 0.0), 1.0), min(max(m[1], 0.0), 1.0), min(max(m[2], 0.0), 1.0), min(max(m[3], 0.0), 1.0))


def achieved(b, m, j):
    """Virtual input ``j`` that the commands ``m`` (a 4-tuple) deliver: ``(B m)[j]`` (``b`` flat, row-major)."""
    r = 4 * j
    return b[r] * m[0] + b[r + 1] * m[1] + b[r + 2] * m[2] + b[r + 3] * m[3]
