"""Frames and attitude (thesis §3.3.1.1, §3.3.1.3, eqs 3.25–3.28).

Inertial frame XYZ = NED (X north, Y east, Z down; origin at home on the ground).
Body frame xyz = FRD (x toward rotor R1, y toward R2, z down through the belly).
Attitude: Z-Y-X Euler angles, yaw psi about Z, then pitch theta about y', then roll phi
about x, passed everywhere (vehicle, pilot, tools) as one :class:`Euler` named tuple, built and
read by name. Angles in rad, rates in rad/s. (The 12-state vector of sitl/dynamics.py keeps the
thesis's layout theta, phi, psi at indices 6-8.)

Quaternions are Hamilton (w, x, y, z) and rotate body vectors into the world frame, the
convention of MAVLink ATTITUDE_QUATERNION (FRD → NED) and of Foxglove/ROS (FLU → ENU).

Plain floats and tuples only: these functions sit on the physics hot path.
"""
from __future__ import annotations

import math
from typing import NamedTuple

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
Quaternion = tuple[float, float, float, float]


class Euler(NamedTuple):
    """Z-Y-X Euler angles (rad): roll φ, pitch θ, yaw ψ (eqs 3.25–3.28). Build it by name,
    ``Euler(phi=..., theta=..., psi=...)``, and read it by name; also used for Euler angle rates."""
    phi: float
    theta: float
    psi: float


def body_to_ned(e: Euler) -> Matrix3:
    """Rotation matrix R = Rz(psi) Ry(theta) Rx(phi), body FRD → NED (eq 3.25)."""
    theta, phi, psi = e.theta, e.phi, e.psi
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    ss, cs = math.sin(psi), math.cos(psi)
    return ((ct * cs, sp * st * cs - cp * ss, cp * st * cs + sp * ss),
            (ct * ss, sp * st * ss + cp * cs, cp * st * ss - sp * cs),
            (-st, sp * ct, cp * ct))


def ned_to_body(e: Euler) -> Matrix3:
    """Rotation matrix R^T = Rx(-phi) Ry(-theta) Rz(-psi), NED → body FRD (eq 3.26)."""
    r = body_to_ned(e)
    return ((r[0][0], r[1][0], r[2][0]),
            (r[0][1], r[1][1], r[2][1]),
            (r[0][2], r[1][2], r[2][2]))


def rotate(m: Matrix3, a: float, b: float, c: float) -> tuple[float, float, float]:
    """Matrix times column vector (a, b, c)."""
    return (m[0][0] * a + m[0][1] * b + m[0][2] * c,
            m[1][0] * a + m[1][1] * b + m[1][2] * c,
            m[2][0] * a + m[2][1] * b + m[2][2] * c)


def body_rates_from_euler_rates(e: Euler, rates: Euler) -> tuple[float, float, float]:
    """(P, Q, R) in rad/s at attitude ``e`` from the Euler angle rates ``rates`` (rad/s, eq 3.27)."""
    theta, phi = e.theta, e.phi
    theta_dot, phi_dot, psi_dot = rates.theta, rates.phi, rates.psi
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    P = phi_dot - psi_dot * st                       # 3.27a
    Q = theta_dot * cp + psi_dot * ct * sp           # 3.27b
    R = psi_dot * ct * cp - theta_dot * sp           # 3.27c
    return P, Q, R


def euler_rates_from_body_rates(e: Euler, P: float, Q: float, R: float) -> Euler:
    """Euler angle rates (rad/s) at attitude ``e`` from the body rates (eq 3.28; singular at theta = ±90°)."""
    theta, phi = e.theta, e.phi
    sp, cp = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    q_r = Q * sp + R * cp
    theta_dot = Q * cp - R * sp                      # 3.28a
    phi_dot = P + q_r * math.sin(theta) / ct         # 3.28b
    psi_dot = q_r / ct                               # 3.28c
    return Euler(phi=phi_dot, theta=theta_dot, psi=psi_dot)


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi); an angle already in range is returned unchanged (bit for bit)."""
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def canonical_euler(e: Euler) -> Euler:
    """The same attitude with theta in [-pi/2, pi/2] and phi, psi in [-pi, pi).

    The integrated state keeps continuous (unwrapped) angles so that the multistep history
    stays smooth; reports (MAVLink ATTITUDE, recordings) use this canonical form.
    """
    theta, phi, psi = e.theta, e.phi, e.psi
    theta = wrap_pi(theta)
    if theta > 0.5 * math.pi:          # (theta, phi, psi) ≡ (pi - theta, phi + pi, psi + pi)
        theta, phi, psi = math.pi - theta, phi + math.pi, psi + math.pi
    elif theta < -0.5 * math.pi:
        theta, phi, psi = -math.pi - theta, phi + math.pi, psi + math.pi
    return Euler(phi=wrap_pi(phi), theta=theta, psi=wrap_pi(psi))


def quaternion_from_euler(e: Euler) -> Quaternion:
    """Hamilton quaternion (w, x, y, z) of the body FRD → NED rotation of eq 3.25."""
    theta, phi, psi = e.theta, e.phi, e.psi
    return _quaternion(math.cos(0.5 * theta), math.sin(0.5 * theta), math.cos(0.5 * phi), math.sin(0.5 * phi),
                       math.cos(0.5 * psi), math.sin(0.5 * psi))


def _quaternion(ct, st, cp, sp, cs, ss) -> Quaternion:
    """(w, x, y, z) from the cosines and sines of the half angles of theta, phi, psi (floats or arrays);
    each product of two is formed once, as the written-out triple products form it (left to right)."""
    cpct, spst, spct, cpst = cp * ct, sp * st, sp * ct, cp * st
    return (cpct * cs + spst * ss,
            spct * cs - cpst * ss,
            cpst * cs + spct * ss,
            cpct * ss - spst * cs)


def quaternion_from_euler_arrays(theta, phi, psi) -> Quaternion:
    """:func:`quaternion_from_euler` of N attitudes (numpy arrays of N): the same operations, with
    sin and cos that give math's bits (sitl.dynamics.array_trig), so the same bits as N calls."""
    import numpy as np
    from sitl.dynamics import array_trig
    sin, cos = array_trig()
    half = 0.5 * np.array((theta, phi, psi))          # one call of each function on the three rows
    (ct, cp, cs), (st, sp, ss) = cos(half), sin(half)
    return _quaternion(ct, st, cp, sp, cs, ss)


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def rotation_from_quaternion(q: Quaternion) -> Matrix3:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def ned_to_enu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """World vector NED → ENU (ROS REP 103, Foxglove): (east, north, up)."""
    return y, x, -z


def frd_to_flu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Body vector FRD → FLU: (forward, left, up)."""
    return x, -y, -z


_H = math.sqrt(0.5)
_Q_ENU_FROM_NED: Quaternion = (0.0, _H, _H, 0.0)    # 180° about (N+E)/√2: swaps X/Y, flips Z
_Q_FRD_FROM_FLU: Quaternion = (0.0, 1.0, 0.0, 0.0)  # 180° about x: flips y and z


def quaternion_ned_frd_to_enu_flu(q: Quaternion) -> Quaternion:
    """Attitude FRD → NED re-expressed as FLU → ENU (what Foxglove's 3D panel expects)."""
    return quaternion_multiply(quaternion_multiply(_Q_ENU_FROM_NED, q), _Q_FRD_FROM_FLU)


# ---------------------------------------------------------------------------------------------
# Geodesy: NED offsets from the home point -> WGS-84 coordinates (flat-earth, valid for the
# few kilometres a flight covers; the error at 1 km is below 0.1 m).

R_EARTH_M = 6378137.0


def ned_to_geodetic(origin: tuple[float, float, float], x: float, y: float, z: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of NED point (x, y, z) m relative to origin (lat, lon, alt)."""
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(x / R_EARTH_M)
    lon = lon0 + math.degrees(y / (R_EARTH_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - z


def geodetic_to_ned(origin: tuple[float, float, float], lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """NED point (x, y, z) m of (lat deg, lon deg, alt m AMSL) relative to origin (lat, lon, alt);
    the inverse of :func:`ned_to_geodetic`."""
    lat0, lon0, alt0 = origin
    x = math.radians(lat - lat0) * R_EARTH_M
    y = math.radians(lon - lon0) * R_EARTH_M * math.cos(math.radians(lat0))
    return x, y, alt0 - alt
