"""Step "dynamics" (optional): identify the links' inertial parameters, the armature and the
friction from an exciting motion, and validate them on a second, held-out one.

The motion: per joint a band-limited Fourier series (HARMONICS harmonics of BASE_HZ, starting
at rest at q = 0), the best of CANDIDATES random ones by the condition number of the nominal
model's regressor, within the soft limits less MARGIN_RAD and under MAX_SPEED_RAD_S. The arm
follows it with the driver's hold plus the nominal model's inverse dynamics as feed-forward.

The model: τ = Y(q, q̇, q̈) π + diag(q̈) J_a + diag(sign q̇) F_c + diag(q̇) F_v, with Y
Pinocchio's joint-torque regressor (``computeJointTorqueRegressor``: 10 parameters per link,
mass, first moments and the inertia about the joint frame's origin), J_a the armature, F_c and
F_v the friction. q̇ and q̈ come from the measured angles by zero-phase filtering (a symmetric
FIR, SMOOTHING_S wide) and central differences; τ is filtered the same way. Rows where a joint
moves slower than SLOW_RAD_S are left out of that joint's equation (the sign of its friction is
not known there).

The estimate: least squares regularised towards the nominal parameters (each parameter scaled
by its nominal size), so that the directions the motion cannot excite — the regressor has
fewer base parameters than columns; the rank is reported — stay nominal instead of wandering.
Then physical consistency: each link's mass > 0 and its second moment of mass about the COM
positive definite (so the inertia is positive definite and obeys the triangle inequality;
projected where not: reported), armature and friction ≥ 0. The identified robot file is the
source DH file with each link's mass, COM, inertia, armature and friction replaced.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from autarep_hw.atomic_file import write_atomically
from autarep_hw.calibration.driver import Driver, link_torque
from autarep_hw.dh import link_frame
from autarep_hw.errors import ConfigError
from autarep_hw.model import RobotModel

BASE_HZ = 0.1
HARMONICS = 3
CANDIDATES = 40
MARGIN_RAD = 0.25
MAX_SPEED_RAD_S = 1.2
IDENTIFY_S = 20.0          # two periods of the exciting motion
VALIDATE_S = 10.0          # one period of another
SMOOTHING_S = 0.02
SLOW_RAD_S = 0.05
DECIMATE = 10
REGULARISATION = 1e-3
PER_LINK = 10


@dataclass(frozen=True)
class Motion:
    """A Fourier-series motion: q(t) = Σₗ a_jl/(ω l) sin(ω l t) − b_jl/(ω l) cos(ω l t) + c_j,
    ω = 2π·BASE_HZ, arrays a, b of shape (n, HARMONICS), c of shape (n,)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2 * math.pi * BASE_HZ
        ls = np.arange(1, HARMONICS + 1)
        s, c = np.sin(w * ls * t), np.cos(w * ls * t)
        q = (self.a / (w * ls)) @ s - (self.b / (w * ls)) @ c + self.c
        qd = self.a @ c + self.b @ s
        qdd = (self.a * w * ls) @ (-s) + (self.b * w * ls) @ c
        return q, qd, qdd


def exciting_motion(robot: RobotModel, seed: int) -> Motion:
    """The best-conditioned of CANDIDATES random motions that keep within the soft limits
    less MARGIN_RAD and under MAX_SPEED_RAD_S, starting at rest at q = 0."""
    rng = np.random.default_rng(seed)
    n = robot.nq
    ts = np.linspace(0.0, 1.0 / BASE_HZ, 200, endpoint=False)
    low, high = robot.lower + MARGIN_RAD, robot.upper - MARGIN_RAD
    best: tuple[float, Motion] | None = None
    data = robot.pin_model.createData()
    for _ in range(CANDIDATES):
        a = rng.normal(0.0, 1.0, (n, HARMONICS))
        b = rng.normal(0.0, 1.0, (n, HARMONICS))
        a[:, -1] -= a.sum(axis=1)                    # q̇(0) = Σ a = 0
        motion = _scaled(robot, a, b, ts, low, high)
        rows = [_regressor(robot, data, *motion(t)) for t in ts[::4]]
        stacked = np.vstack(rows)
        norms = np.linalg.norm(stacked, axis=0)
        used = norms > 1e-9 * norms.max()
        condition = float(np.linalg.cond(stacked[:, used] / norms[used]))
        if best is None or condition < best[0]:
            best = (condition, motion)
    assert best is not None
    return best[1]


def _scaled(robot: RobotModel, a: np.ndarray, b: np.ndarray, ts: np.ndarray,
            low: np.ndarray, high: np.ndarray) -> Motion:
    """The motion of a, b scaled per joint to fill its range and speed limit, from q(0) = 0."""
    w = 2 * math.pi * BASE_HZ
    ls = np.arange(1, HARMONICS + 1)
    c = (b / (w * ls)).sum(axis=1)                   # q(0) = 0
    unit = Motion(a, b, c)
    qs = np.array([unit(t)[0] for t in ts])
    qds = np.array([unit(t)[1] for t in ts])
    reach = np.minimum(high / np.maximum(qs.max(axis=0), 1e-9),
                       low / np.minimum(qs.min(axis=0), -1e-9))
    scale = np.minimum(reach, MAX_SPEED_RAD_S / np.abs(qds).max(axis=0))[:, None]
    return Motion(a * scale, b * scale, c * scale[:, 0])


def _regressor(robot: RobotModel, data: pin.Data, q: np.ndarray, qd: np.ndarray,
               qdd: np.ndarray) -> np.ndarray:
    """[Y(q, q̇, q̈) | diag(q̈) | diag(sign q̇) | diag(q̇)], shape (n, 13 n)."""
    y = pin.computeJointTorqueRegressor(robot.pin_model, data, q, qd, qdd)
    return np.hstack([y, np.diag(qdd), np.diag(np.sign(qd)), np.diag(qd)])


def nominal_parameters(robot: RobotModel, coulomb: np.ndarray | None = None,
                       viscous: np.ndarray | None = None) -> np.ndarray:
    """θ = [π_1 … π_n, armature, Coulomb, viscous] of the model (friction: as given where not
    NaN, else the model's nominal)."""
    model = robot.pin_model
    inertial = [model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)]
    drive = robot.drive
    coulomb = drive.coulomb_nm if coulomb is None else np.where(np.isnan(coulomb),
                                                                drive.coulomb_nm, coulomb)
    viscous = drive.viscous_nm_s if viscous is None else np.where(np.isnan(viscous),
                                                                  drive.viscous_nm_s, viscous)
    return np.concatenate([*inertial, model.armature, coulomb, viscous])


@dataclass
class Recording:
    """Samples of one motion: t [s] (N,), q [rad] (N, n), τ applied [N·m] (N, n)."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray


def record(driver: Driver, motion: Motion, seconds: float,
           progress: Callable[[float], None] | None = None) -> Recording:
    """Follow ``motion`` for ``seconds`` (all joints: hold targets on the motion, the nominal
    inverse dynamics as feed-forward) and record what the arm did."""
    robot = driver.robot
    n = robot.nq
    for j in range(n):
        driver.hold(j, float(driver.q()[j]))
    ts, qs, taus = [], [], []
    t0 = driver.t
    steps = round(seconds / driver.dt)
    for k in range(steps):
        q_d, qd_d, qdd_d = motion(driver.t - t0)
        for j in range(n):
            driver.modes[j].target = float(q_d[j])
        q = driver.q()
        driver.feedforward = robot.inverse_dynamics(q, qd_d, qdd_d) - robot.gravity(q)
        state = driver.period()
        ts.append(driver.t)
        qs.append(driver.q(state))
        taus.append(driver.tau if state.tau_applied is None else state.tau_applied)
        if progress is not None and k % 2000 == 0:
            progress(k / steps)
    driver.feedforward = np.zeros(n)
    driver.run(0.3)
    return Recording(np.array(ts), np.array(qs), np.array(taus))


def derivatives(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Zero-phase smoothed q, q̇, q̈ and τ, decimated by DECIMATE, edges dropped."""
    dt = float(np.median(np.diff(rec.t)))
    width = max(3, round(SMOOTHING_S / dt) | 1)
    kernel = np.hanning(width + 2)[1:-1]
    kernel /= kernel.sum()

    def smooth(x: np.ndarray) -> np.ndarray:
        return np.column_stack([np.convolve(x[:, j], kernel, mode="same")
                                for j in range(x.shape[1])])
    q = smooth(rec.q)
    qd = smooth(np.gradient(q, dt, axis=0))
    qdd = smooth(np.gradient(qd, dt, axis=0))
    tau = smooth(rec.tau)
    keep = slice(3 * width, len(rec.t) - 3 * width, DECIMATE)
    return q[keep], qd[keep], qdd[keep], tau[keep]


def stack(robot: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
          tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stacked regressor rows and the links' torques (the applied ones less the gears'
    loss, ``link_torque``), without the rows of slow joints."""
    data = robot.pin_model.createData()
    tau = link_torque(robot, tau, qd)
    rows, torques = [], []
    for k in range(len(q)):
        y = _regressor(robot, data, q[k], qd[k], qdd[k])
        moving = np.abs(qd[k]) >= SLOW_RAD_S
        rows.append(y[moving])
        torques.append(tau[k][moving])
    return np.vstack(rows), np.concatenate(torques)


@dataclass
class DynamicsResult:
    """The identified θ (as ``nominal_parameters``), the nominal one, the regressor's rank
    (base parameters) of its columns, the links projected to consistency, and the torque
    prediction RMS [N·m] per joint on the held-out motion for both models."""

    theta: np.ndarray
    theta_nominal: np.ndarray
    rank: int
    columns: int
    projected: list[str]
    validation_rms_nm: np.ndarray
    nominal_rms_nm: np.ndarray

    @property
    def improvement(self) -> float:
        """Nominal over identified prediction RMS (all joints together)."""
        return float(np.sqrt(np.mean(self.nominal_rms_nm ** 2))
                     / np.sqrt(np.mean(self.validation_rms_nm ** 2)))


def exciting_motions(robot: RobotModel, seed: int = 0) -> tuple[Motion, Motion]:
    """The identification motion and the held-out one (computed before the arm is enabled:
    a real-time board's watchdog does not wait for the search)."""
    return exciting_motion(robot, seed), exciting_motion(robot, seed + 1)


def record_motions(driver: Driver, motions: tuple[Motion, Motion],
                   progress: Callable[[float], None] | None = None
                   ) -> tuple[Recording, Recording]:
    """Run both motions on the arm and record them."""
    training = record(driver, motions[0], IDENTIFY_S,
                      None if progress is None else (lambda f: progress(0.65 * f)))
    validation = record(driver, motions[1], VALIDATE_S,
                        None if progress is None else (lambda f: progress(0.65 + 0.35 * f)))
    return training, validation


def identify(robot: RobotModel, recordings: tuple[Recording, Recording],
             coulomb: np.ndarray | None, viscous: np.ndarray | None) -> DynamicsResult:
    """Estimate, project and validate from the recordings (after the arm is disabled: this
    takes seconds of computation)."""
    training, validation = recordings
    theta_nominal = nominal_parameters(robot, coulomb, viscous)
    y, tau = stack(robot, *derivatives(training))
    theta, rank = _estimate(y, tau, theta_nominal, robot)
    theta, projected = _consistent(theta, theta_nominal, robot)
    held_out = derivatives(validation)
    yv, tauv = stack(robot, *held_out)
    joint_of_row = _joint_of_rows(robot, *held_out)

    def rms(parameters: np.ndarray) -> np.ndarray:
        return np.array([np.sqrt(np.mean((yv[joint_of_row == j] @ parameters
                                          - tauv[joint_of_row == j]) ** 2))
                         for j in range(robot.nq)])
    return DynamicsResult(theta, theta_nominal, rank, y.shape[1], projected, rms(theta),
                          rms(theta_nominal))


def _joint_of_rows(robot: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                   tau: np.ndarray) -> np.ndarray:
    """Which joint each row of ``stack`` belongs to."""
    return np.concatenate([np.flatnonzero(np.abs(qd[k]) >= SLOW_RAD_S) for k in range(len(q))])


def _estimate(y: np.ndarray, tau: np.ndarray, theta_nominal: np.ndarray,
              robot: RobotModel) -> tuple[np.ndarray, int]:
    """Least squares regularised towards θ_nominal, each parameter scaled by its nominal size
    (per link: the link's mass, first moment or largest inertia for zero-valued entries)."""
    n = robot.nq
    scale = np.abs(theta_nominal).astype(float)
    for i in range(n):
        block = theta_nominal[i * PER_LINK:(i + 1) * PER_LINK]
        floors = [abs(block[0])] + [max(np.abs(block[1:4]).max(), 1e-3)] * 3 \
            + [max(np.abs(block[4:]).max(), 1e-4)] * 6
        scale[i * PER_LINK:(i + 1) * PER_LINK] = np.maximum(scale[i * PER_LINK:(i + 1) * PER_LINK],
                                                           floors)
    scale[PER_LINK * n:] = np.maximum(scale[PER_LINK * n:], 1e-3)
    ys = y * scale
    norms = np.linalg.norm(ys, axis=0)
    rank = int(np.linalg.matrix_rank(ys / np.maximum(norms, 1e-12), tol=1e-6 * len(ys) ** 0.5))
    lam = REGULARISATION * float(np.mean(norms ** 2))
    lhs = ys.T @ ys + lam * np.eye(ys.shape[1])
    rhs = ys.T @ tau + lam * (theta_nominal / scale)
    return np.linalg.solve(lhs, rhs) * scale, rank


def _consistent(theta: np.ndarray, theta_nominal: np.ndarray,
                robot: RobotModel) -> tuple[np.ndarray, list[str]]:
    """Each link a rigid body: mass > 0 and a second-moment matrix Σ = ½ tr(I)·1 − I about the
    COM that is positive definite (so I is, and its principal moments satisfy the triangle
    inequality) — else projected: the mass at least 1 % of the nominal, Σ's eigenvalues at
    least 1 % of the nominal smallest — and armature and friction ≥ 0."""
    n = robot.nq
    out, projected = theta.copy(), []
    for i, name in enumerate(robot.joint_names):
        part = slice(i * PER_LINK, (i + 1) * PER_LINK)
        nominal = pin.Inertia.FromDynamicParameters(theta_nominal[part])
        floor = 0.01 * max(float(np.linalg.eigvalsh(_second_moment(nominal.inertia)).min()),
                           1e-9)
        estimated = pin.Inertia.FromDynamicParameters(out[part]) if out[part][0] > 0 else None
        if estimated is not None and \
                np.linalg.eigvalsh(_second_moment(estimated.inertia)).min() > floor:
            continue
        projected.append(name)
        body = estimated if estimated is not None else nominal
        moments, axes = np.linalg.eigh(_second_moment(body.inertia))
        sigma = axes @ np.diag(np.maximum(moments, floor)) @ axes.T
        inertia = np.trace(sigma) * np.eye(3) - sigma
        mass = max(float(body.mass), 0.01 * float(nominal.mass))
        out[part] = pin.Inertia(mass, body.lever, inertia).toDynamicParameters()
    out[PER_LINK * n:] = np.maximum(out[PER_LINK * n:], 0.0)
    return out, projected


def _second_moment(inertia: np.ndarray) -> np.ndarray:
    """Σ = ∫ r rᵀ dm from the inertia I = tr(Σ)·1 − Σ (both about the COM) [kg·m²]."""
    return 0.5 * np.trace(inertia) * np.eye(3) - inertia


def write_robot_file(path: Path, result: DynamicsResult, robot: RobotModel,
                     note: str) -> None:
    """The robot's DH file with each link's mass, COM, inertia (about the COM, in link frame
    i), armature and friction replaced by the identified ones; written atomically."""
    import tomli_w
    source = Path(robot.source)
    if source.suffix != ".toml":
        raise ConfigError(f"dynamics: the identified model is written as a DH robot file; "
                          f"{source} is not one (a .toml DH file is needed)")
    doc = tomllib.loads(source.read_text())
    n = robot.nq
    theta = result.theta
    for i, link in enumerate(doc["link"]):
        joint_body = pin.Inertia.FromDynamicParameters(theta[i * PER_LINK:(i + 1) * PER_LINK])
        frame = link_frame(doc["convention"], float(link["a"]), float(link["alpha"]),
                           float(link["d"]))
        body = frame.actInv(joint_body)
        inertia = body.inertia
        link["mass"] = round(float(body.mass), 9)
        link["com"] = [round(float(v), 9) for v in body.lever]
        link["inertia"] = [round(float(v), 12) for v in (inertia[0, 0], inertia[1, 1],
                                                        inertia[2, 2], inertia[0, 1],
                                                        inertia[1, 2], inertia[0, 2])]
        link["armature"] = round(float(theta[PER_LINK * n + i]), 9)
        link["coulomb_nm"] = round(float(theta[PER_LINK * n + n + i]), 6)
        link["viscous_nm_s"] = round(float(theta[PER_LINK * n + 2 * n + i]), 6)
        link["assumption"] = "identified"
    doc["assumption"] = note
    doc["name"] = f"{doc.get('name', source.stem)}-identified"
    write_atomically(path, tomli_w.dumps(doc))
