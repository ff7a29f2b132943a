"""The per-joint float loops of a control period, compiled (``joint_loops.c``, built on install).

Every array is float64 and C-contiguous, shape (n,) unless said; the functions write into the
``out``-style arrays they are given (preallocated by the caller: no allocation per period) and
check only the lengths and the dtype. The arithmetic is the Python of the loops they replaced,
in the same order, with no fused multiply-add: the same doubles, bit for bit.
"""

import numpy as np

FloatArray = np.ndarray

# the Coulomb friction and the gear loss are smoothed over ±this speed [rad/s]
FRICTION_SMOOTHING_RAD_S: float

def drive_envelope(v: FloatArray, limit: FloatArray, no_load: FloatArray, low: FloatArray,
                   high: FloatArray) -> None:
    """The DC-servo drive's torque range per joint at speeds v [rad/s], into low and high
    [N·m]: the full current limit ``limit`` [N·m] against the motion (braking), in its direction
    falling linearly to zero at the no-load speed ``no_load`` [rad/s] (back-EMF), zero beyond
    it. An ideal drive is ``no_load`` = inf: ± limit at every speed."""

def drive_clamp(tau: FloatArray, v: FloatArray, limit: FloatArray, no_load: FloatArray,
                out: FloatArray) -> None:
    """tau [N·m] clamped to ``drive_envelope`` at v [rad/s], into out (which may be tau)."""

def gear_output(tau: FloatArray, v: FloatArray, loss: FloatArray, out: FloatArray) -> None:
    """What a gear passes on when its motor gives tau [N·m] at v [rad/s], into out:
    tau − loss·|tau|·tanh(v / 0.02 rad/s), the loss (1 − η of the transmitted torque) against
    the motion, smoothed like the Coulomb friction; loss = 0 for a lossless gear."""

def joint_torque(q: FloatArray, v: FloatArray, tau_in: FloatArray, joints: FloatArray,
                 out: FloatArray) -> None:
    """τ_in − f(q̇) + τ_stop(q, q̇) [N·m] into out, at q [rad], v [rad/s] under input torque
    tau_in [N·m]. ``joints``, shape (n, 6): each joint's Coulomb friction [N·m], viscous
    friction [N·m·s/rad], lower and upper stop [rad], stop stiffness [N·m/rad] and damping
    [N·m·s/rad]. f(q̇) = Coulomb·tanh(q̇ / 0.02 rad/s) + viscous·q̇; the stop is a one-sided
    spring-damper that pushes the joint back into its range and never pulls it towards the
    stop."""

def advance(q: FloatArray, v: FloatArray, dq: FloatArray, dv: FloatArray, h: float,
            q_out: FloatArray, v_out: FloatArray) -> None:
    """One explicit step of length h [s]: q_out = q + h·dq [rad], v_out = v + h·dv [rad/s]
    (the outputs may be the inputs)."""

def encoder_reading(shaft: FloatArray, direction: FloatArray, offset: FloatArray,
                    noise: FloatArray, counts_per_rad: FloatArray, rad_per_count: FloatArray,
                    out: FloatArray) -> None:
    """What an encoder reads [rad] at the shaft angle ``shaft`` [rad]: raw = direction·shaft +
    offset + noise, then, where counts_per_rad [1/rad] > 0, floored to a whole count
    (floor(raw·counts_per_rad)·rad_per_count); unquantised elsewhere."""

def filtered_velocity(q: FloatArray, q_prev: FloatArray, v: FloatArray, alpha: float,
                      inv_dt: float, out: FloatArray) -> None:
    """The low-passed backward difference: out = v + alpha·((q − q_prev)·inv_dt − v) [rad/s],
    inv_dt = 1/Δt [1/s]; then q_prev ← q (the next sample's previous)."""

def state_within_limits(q: FloatArray, qd: FloatArray, q_prev: FloatArray, dt: float,
                        interval: float, lower: FloatArray, upper: FloatArray,
                        velocity_limit: FloatArray) -> bool:
    """True when every joint has lower ≤ q ≤ upper and lower ≤ q + q̇·dt ≤ upper [rad] (now and
    one period dt [s] ahead), |q̇| ≤ velocity_limit [rad/s] and |q − q_prev| ≤ velocity_limit ×
    interval (the raw step since the previous sample, interval [s] before); False as soon as
    one has not, or is NaN."""

def all_within(value: FloatArray, bound: FloatArray) -> bool:
    """True when every joint has |value| ≤ bound; False otherwise or on NaN."""

def all_finite(value: FloatArray) -> bool:
    """True when no value is NaN or ±inf."""

def limit_command(tau: FloatArray, previous: FloatArray, limit: FloatArray, rate: FloatArray,
                  interval: float, out: FloatArray) -> int:
    """The command to write into out [N·m]: tau clamped to ± limit and to within rate [N·m/s] ×
    interval [s] of ``previous``. Returns how many joints were limited, or −1 (out unfinished)
    when a value of tau is not finite."""
