"""autarep_hw.joint_loops, the compiled per-joint loops: each against its formula written in
NumPy (random joints and states), their edge cases (stops that only push, NaN fails a check,
a non-finite command), and their argument checks (a wrong dtype or length is an error, not a
read past the end)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autarep_hw import joint_loops as jl

N = 5
RNG = np.random.default_rng(3)


def test_joint_torque_is_friction_plus_a_stop_that_only_pushes_out() -> None:
    """f = coulomb·tanh(q̇/0.02) + viscous·q̇; outside a stop a spring-damper, clipped so it
    never pulls the joint further in."""
    coulomb, viscous = RNG.uniform(0, 1, N), RNG.uniform(0, 0.5, N)
    lower, upper = -RNG.uniform(1, 2, N), RNG.uniform(1, 2, N)
    k, c = RNG.uniform(10, 1000, N), RNG.uniform(1, 50, N)
    joints = np.ascontiguousarray(np.column_stack((coulomb, viscous, lower, upper, k, c)))
    out = np.empty(N)
    for _ in range(500):
        q, v, tau_in = RNG.uniform(-2.5, 2.5, N), RNG.normal(0, 2, N), RNG.normal(0, 3, N)
        below, above = np.maximum(lower - q, 0), np.maximum(q - upper, 0)
        stop = np.maximum(k * below - c * v, 0) * (below > 0) \
            - np.maximum(k * above + c * v, 0) * (above > 0)
        expected = (tau_in - coulomb * np.tanh(v / jl.FRICTION_SMOOTHING_RAD_S) - viscous * v
                    + stop)
        jl.joint_torque(q, v, tau_in, joints, out)
        np.testing.assert_allclose(out, expected, atol=1e-12)
    # pressed 0.1 rad into the upper stop and moving further in: pushed back out …
    q_in, q_out = np.full(N, upper[0] + 0.1), np.full(N, lower[0] - 0.1)
    zero = np.zeros(N)
    stiff = np.tile([0.0, 0.0, lower[0], upper[0], 100.0, 1.0], (N, 1))
    jl.joint_torque(q_in, np.full(N, 1.0), zero, stiff, out)
    assert np.all(out < 0)
    # … but leaving it fast enough, never pulled back in
    jl.joint_torque(q_in, np.full(N, -50.0), zero, stiff, out)
    assert np.all(out == 0)
    jl.joint_torque(q_out, np.full(N, 50.0), zero, stiff, out)
    assert np.all(out == 0)


def test_the_drive_envelope_clamp_and_gear() -> None:
    """The envelope: the whole limit against the motion, falling linearly to zero at the
    no-load speed along it; an infinite no-load speed is the ideal drive (± the limit)."""
    limit, no_load = RNG.uniform(1, 20, N), RNG.uniform(1, 5, N)
    low, high, clamped, geared = (np.empty(N) for _ in range(4))
    for _ in range(300):
        v, tau = RNG.normal(0, 3, N), RNG.normal(0, 15, N)
        share = np.clip(1 - np.abs(v) / no_load, 0, None)
        jl.drive_envelope(v, limit, no_load, low, high)
        np.testing.assert_array_equal(low, np.where(v < 0, -limit * share, -limit))
        np.testing.assert_array_equal(high, np.where(v > 0, limit * share, limit))
        jl.drive_clamp(tau, v, limit, no_load, clamped)
        np.testing.assert_array_equal(clamped, np.minimum(np.maximum(tau, low), high))
        loss = RNG.uniform(0, 0.5, N)
        jl.gear_output(clamped, v, loss, geared)
        np.testing.assert_allclose(geared, clamped - loss * np.abs(clamped) * np.tanh(
            v / jl.FRICTION_SMOOTHING_RAD_S), atol=1e-12)
    jl.drive_envelope(RNG.normal(0, 100, N), limit, np.full(N, math.inf), low, high)
    np.testing.assert_array_equal(low, -limit)
    np.testing.assert_array_equal(high, limit)
    tau = np.array([1.0, -30.0, 30.0, 0.5, -0.5])
    jl.drive_clamp(tau, np.zeros(N), limit, no_load, tau)            # in place
    np.testing.assert_array_equal(tau, np.clip([1.0, -30.0, 30.0, 0.5, -0.5], -limit, limit))


def test_advance_encoder_and_velocity() -> None:
    q, v, dq, dv = (RNG.normal(0, 1, N) for _ in range(4))
    q_out, v_out = np.empty(N), np.empty(N)
    jl.advance(q, v, dq, dv, 1e-3, q_out, v_out)
    np.testing.assert_array_equal(q_out, q + 1e-3 * dq)
    np.testing.assert_array_equal(v_out, v + 1e-3 * dv)
    # the encoder: direction, offset, noise, then floored to whole counts where quantised
    counts = np.array([4096.0, 0.0, 1000.0, 65536.0, 0.0])
    per_rad = counts / (2 * math.pi)
    step = np.where(counts > 0, 2 * math.pi / np.maximum(counts, 1.0), 0.0)
    direction, offset, noise = np.array([1.0, -1, 1, -1, 1]), RNG.normal(0, 1, N), \
        RNG.normal(0, 1e-3, N)
    reading = np.empty(N)
    jl.encoder_reading(q, direction, offset, noise, per_rad, step, reading)
    raw = direction * q + offset + noise
    np.testing.assert_array_equal(reading, np.where(counts > 0, np.floor(raw * per_rad) * step,
                                                    raw))
    assert np.all((raw - reading)[counts > 0] >= 0)
    assert np.all((raw - reading)[counts > 0] < step[counts > 0])
    # the velocity filter, and the previous sample it keeps
    q_prev, velocity = q.copy(), np.empty(N)
    jl.filtered_velocity(q_out, q_prev, v, 0.3, 1e3, velocity)
    np.testing.assert_array_equal(velocity, v + 0.3 * ((q_out - q) * 1e3 - v))
    np.testing.assert_array_equal(q_prev, q_out)


def test_the_supervisors_checks() -> None:
    lower, upper, v_max = np.full(N, -1.0), np.full(N, 1.0), np.full(N, 2.0)
    q, qd = np.zeros(N), np.zeros(N)
    assert jl.state_within_limits(q, qd, q, 1e-3, 1e-3, lower, upper, v_max)
    for j in range(N):
        for bad_q, bad_qd, step in ((1.01, 0.0, 0.0), (0.9995, 1.0, 0.0), (0.0, 2.01, 0.0),
                                    (0.0, 0.0, 0.003), (math.nan, 0.0, 0.0),
                                    (0.0, math.nan, 0.0)):
            x, xd, prev = q.copy(), qd.copy(), q.copy()
            x[j], xd[j], prev[j] = bad_q, bad_qd, bad_q - step
            assert not jl.state_within_limits(x, xd, prev, 1e-3, 1e-3, lower, upper, v_max)
    assert jl.all_within(np.array([1.0, -1.0, 0, 0, 0]), np.ones(N))
    assert not jl.all_within(np.array([1.0, -1.01, 0, 0, 0]), np.ones(N))
    assert not jl.all_within(np.array([math.nan, 0, 0, 0, 0]), np.ones(N))
    assert jl.all_finite(np.array([1e308, -1e308, 0, 0, 0]))
    for bad in (math.nan, math.inf, -math.inf):
        assert not jl.all_finite(np.array([0, 0, 0, 0, bad]))


def test_limit_command_clamps_to_the_limit_and_the_rate() -> None:
    limit, rate = np.full(N, 10.0), np.full(N, 1000.0)          # 1 N·m per ms
    previous = np.array([0.0, 9.5, -9.5, 3.0, 0.0])
    tau = np.array([0.5, 20.0, -20.0, 1.0, -5.0])
    out = np.empty(N)
    assert jl.limit_command(tau, previous, limit, rate, 1e-3, out) == 4
    np.testing.assert_array_equal(out, [0.5, 10.0, -10.0, 2.0, -1.0])
    assert jl.limit_command(out, out.copy(), limit, rate, 1e-3, np.empty(N)) == 0
    tau[3] = math.inf
    assert jl.limit_command(tau, previous, limit, rate, 1e-3, out) == -1


def test_wrong_arguments_are_errors() -> None:
    out = np.empty(N)
    with pytest.raises(TypeError, match="v: expected a float64 array"):
        jl.drive_envelope(np.zeros(N, dtype=np.float32), np.ones(N), np.ones(N), out, out)
    with pytest.raises(ValueError, match="limit: expected 5 values, got 4"):
        jl.drive_envelope(np.zeros(N), np.ones(4), np.ones(N), out, out)
    with pytest.raises(ValueError, match="joints: expected 30 values, got 25"):
        jl.joint_torque(np.zeros(N), np.zeros(N), np.zeros(N), np.zeros((N, N)), out)
    with pytest.raises(TypeError, match="takes 2 arguments"):
        jl.all_within(np.zeros(N))
    with pytest.raises(TypeError, match="must be real number"):
        jl.advance(out, out, out, out, "1e-3", out, out)
    # inputs may be read-only or strided (a backend's views), outputs must be writable
    readonly = np.frombuffer(np.ones(N).tobytes())
    assert jl.all_within(np.zeros(2 * N)[::2], readonly)
    assert not jl.all_within(np.arange(2.0 * N)[::-2], np.full(N, 8.5))
    with pytest.raises(ValueError, match="value: expected a contiguous array"):
        jl.all_within(np.zeros((N, 2))[:, :1].T, np.ones(N))
    with pytest.raises(ValueError, match="not C-contiguous"):
        jl.advance(out, out, out, out, 1e-3, np.empty(2 * N)[::2], out)
    readonly.flags.writeable = False
    with pytest.raises((TypeError, BufferError, ValueError)):
        jl.advance(out, out, out, out, 1e-3, readonly, out)
