"""The paper's figures (matplotlib, headless Agg), drawn from logged runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from autarep_hw.faces.jobs import JobResult

JOINTS = ["waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]
plt.rcParams.update({"font.size": 10, "axes.grid": True, "grid.alpha": 0.3,
                     "figure.dpi": 110, "savefig.bbox": "tight"})


def _tracking(ax: Axes, r: JobResult, j: int, title: str) -> None:
    c = r.columns
    ax.plot(c["t"], c["q_d"][:, j], "k--", lw=1.2, label="reference q_d")
    ax.plot(c["t"], c["q"][:, j], "C0", lw=1.4, label="joint q")
    ax.set(title=title, xlabel="time [s]", ylabel=f"{JOINTS[j]} angle [rad]")
    ax.legend(loc="lower right")


def _torque(ax: Axes, r: JobResult, j: int) -> None:
    c = r.columns
    ax.plot(c["t"], c["tau"][:, j], "C3", lw=0.8)
    ax.set(xlabel="time [s]", ylabel=f"{JOINTS[j]} torque [N·m]")


def fig3(out: Path, sign: JobResult, sat: JobResult) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for col, (r, name) in enumerate(((sign, "sign(S): chattering"),
                                     (sat, "boundary layer sat(S/φ)"))):
        _tracking(axes[0, col], r, 0, f"Fig. 3 — SMC step, waist, {name}")
        _torque(axes[1, col], r, 0)
    fig.savefig(out / "fig3_smc_step_waist.png")
    plt.close(fig)


def fig_pair(out: Path, name: str, left: tuple[JobResult, int, str],
             right: tuple[JobResult, int, str]) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, (r, j, title) in zip(axes, (left, right), strict=True):
        _tracking(ax, r, j, title)
    fig.savefig(out / name)
    plt.close(fig)


def fig5(out: Path, r: JobResult) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _tracking(axes[0], r, 1, "Fig. 5 — PBC step, shoulder")
    _torque(axes[1], r, 1)
    axes[1].set_title("torque stays at the gravity load after settling", fontsize=9)
    fig.savefig(out / "fig5_pbc_step_shoulder.png")
    plt.close(fig)


def fig8(out: Path, runs: dict[tuple[str, str], JobResult]) -> None:
    fig, axes = plt.subplots(5, 1, figsize=(9, 10), sharex=True)
    truth = runs[("pbc", "momentum")].columns
    for j, ax in enumerate(axes):
        ax.plot(truth["t"], truth["d_true"][:, j], "k", lw=2.0, label="true lumped d")
        for obs, style in (("paper", "C1"), ("ndob", "C2"), ("momentum", "C0")):
            c = runs[("pbc", obs)].columns
            ax.plot(c["t"], c["d_hat"][:, j], style, lw=0.9, label=f"d̂ {obs}")
        ax.set_ylabel(f"{JOINTS[j]} [N·m]")
    axes[0].set_title("Fig. 8 — disturbance estimate d̂ against the true disturbance (PBC runs)")
    axes[0].legend(ncol=4, loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.savefig(out / "fig8_do_estimate.png")
    plt.close(fig)


def fig9(out: Path, runs: dict[tuple[str, str], JobResult], amplitude: np.ndarray) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, controller, label in zip(axes, ("smc", "pbc"), ("(a) SMC", "(b) PBC"), strict=True):
        for obs, style in (("none", "C3"), ("paper", "C1"), ("ndob", "C2"), ("momentum", "C0")):
            c = runs[(controller, obs)].columns
            err = (np.abs(c["q_d"] - c["q"]) / amplitude * 100).max(axis=1)
            ax.semilogy(c["t"], np.maximum(err, 1e-4), style, lw=0.9,
                        label="without DO" if obs == "none" else f"with DO: {obs}")
        ax.axvline(1.0, color="grey", ls=":", lw=1)
        ax.set(title=f"Fig. 9 {label} — worst-joint tracking error", xlabel="time [s]",
               ylim=(1e-3, 200))
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_ylabel("max over joints |q_d − q| / step [%]")
    fig.savefig(out / "fig9_with_without_do.png")
    plt.close(fig)


def fig10(out: Path, margin: dict[str, Any]) -> None:
    """Max error against the sample-to-torque delay (``delay_margin.table``)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    periods = np.array(margin["delay_periods"])
    for ax, controller, label in zip(axes, ("smc", "pbc"), ("(a) SMC", "(b) PBC"), strict=True):
        for obs, style in (("none", "C3"), ("paper", "C1"), ("ndob", "C2"), ("momentum", "C0")):
            errors = margin["runs"][f"{controller}+{obs}"]
            ax.semilogy(periods, errors, style, marker="o", ms=4,
                        label="without DO" if obs == "none" else f"with DO: {obs}")
        ax.axvline(1.0, color="grey", ls=":", lw=1)
        ax.set(title=f"Fig. 10 {label} — delay margin", xlabel="sample-to-torque delay "
               f"[periods of {1e3 / margin['rate_hz']:g} ms]")
        ax.legend(fontsize=8, loc="center left")
    axes[0].set_ylabel("max error % (Table 1 scenario)")
    fig.savefig(out / "fig10_delay_margin.png")
    plt.close(fig)


def fig13(out: Path, rates: dict[str, Any]) -> None:
    """Max error against the loop rate, per law and observer, on both scenarios
    (``rates.table``); a run that stopped is a cross at its error so far."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    hz = np.array(rates["rates_hz"])
    for row, (scenario, file) in enumerate(rates["scenarios"].items()):
        for col, controller in enumerate(("smc", "pbc")):
            ax = axes[row, col]
            for obs, style in (("none", "C3"), ("paper", "C1"), ("ndob", "C2"),
                               ("momentum", "C0")):
                key = f"{scenario} {controller}+{obs}"
                errors = np.array(rates["runs"][key])
                ax.loglog(hz, errors, style, marker="o", ms=4,
                          label="without DO" if obs == "none" else f"with DO: {obs}")
                stopped = np.array([s != "completed" for s in rates["stops"][key]])
                ax.plot(hz[stopped], errors[stopped], "kx", ms=9)
            ax.set(title=f"Fig. 13 — {controller.upper()}, {file}", xticks=hz,
                   xticklabels=[f"{r:g}" for r in hz])
            ax.legend(fontsize=8, loc="center right")
    for ax in axes[1]:
        ax.set_xlabel("loop rate [Hz]")
    for ax in axes[:, 0]:
        ax.set_ylabel("max error %")
    fig.savefig(out / "fig13_error_vs_rate.png")
    plt.close(fig)


def fig14(out: Path, results: list[JobResult], table: dict[str, Any], robot: Any) -> None:
    """Pick and place (``pick_and_place.table``): the tool's path from above and from the side,
    its error over the task, d̂ on the shoulder and the elbow, and the largest error while
    carrying, without a DO and with each; the carrying phase shaded."""
    from autarep_hw import kinematics
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    styles = {"none": "C3", "paper": "C1", "ndob": "C2", "momentum": "C0"}
    carrying = table["phases_s"]["carrying"]
    for r in results:
        observer = r.job.tag["observer"]
        c = r.columns
        p, p_d = (kinematics.tool_positions(robot, c[k]) for k in ("q", "q_d"))
        label = "without DO" if observer == "none" else f"with DO: {observer}"
        if observer == "momentum":
            for ax, k in ((axes[0, 0], 1), (axes[0, 1], 2)):
                ax.plot(p_d[:, 0], p_d[:, k], "k--", lw=1, label="reference")
                ax.plot(p[:, 0], p[:, k], styles[observer], lw=1.2, label=label)
        error = np.linalg.norm(p - p_d, axis=1) * 1e3
        axes[0, 2].semilogy(c["t"], np.maximum(error, 1e-4), styles[observer], lw=0.8,
                            label=label)
        axes[1, 0].plot(c["t"], c["d_hat"][:, 1], styles[observer], lw=0.8, label=label)
        axes[1, 1].plot(c["t"], c["d_hat"][:, 2], styles[observer], lw=0.8, label=label)
    axes[0, 0].set(title="Fig. 14 — the tool's path from above", xlabel="x [m]", ylabel="y [m]")
    axes[0, 1].set(title="from the side", xlabel="x [m]", ylabel="z [m]")
    axes[0, 2].set(title="the tool's position error", xlabel="time [s]", ylabel="[mm]")
    axes[1, 0].set(title="d̂, shoulder (without DO: 0)", xlabel="time [s]", ylabel="[N·m]")
    axes[1, 1].set(title="d̂, elbow", xlabel="time [s]", ylabel="[N·m]")
    for ax in (axes[0, 2], axes[1, 0], axes[1, 1]):
        ax.axvspan(*carrying, color="0.85", zorder=0, label="carrying 0.5 kg")
    rows = table["rows"]
    axes[1, 2].bar([r["observer"] for r in rows], [r["carrying_max_mm"] for r in rows],
                   color=[styles[r["observer"]] for r in rows])
    axes[1, 2].set(title="largest error while carrying", ylabel="[mm]")
    for ax in axes.flat[:5]:
        ax.legend(fontsize=7, loc="best")
    fig.savefig(out / "fig14_pick_and_place.png")
    plt.close(fig)


def fig11(out: Path, ideal: JobResult, servo: JobResult, robot: Any) -> None:
    """A 0.9 rad waist step (SMC, momentum DO) on the ideal drive and on the DC-servo drive:
    angle, speed against the no-load speed, torque inside the speed envelope."""
    j = 0
    limit = float(robot.torque_limit[j])
    no_load = float(robot.drive.no_load_speed_rad_s[j])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for r, name, style in ((ideal, "ideal torque source", "C7"),
                           (servo, "DC servo", "C0")):
        c = r.columns
        axes[0].plot(c["t"], c["q"][:, j], style, lw=1.4, label=name)
        axes[1].plot(c["t"], c["qd"][:, j], style, lw=1.2, label=name)
        axes[2].plot(c["t"], c["tau"][:, j], style, lw=0.9, label=f"{name}: command")
    c = servo.columns
    axes[0].plot(c["t"], c["q_d"][:, j], "k--", lw=1.0, label="reference")
    for sign in (1, -1):
        axes[1].axhline(sign * no_load, color="C3", ls=":", lw=1)
    speed = c["qd"][:, j]
    envelope = limit * np.clip(1 - np.abs(speed) / no_load, 0, 1) * np.sign(speed)
    envelope[np.abs(speed) < 0.05] = np.nan       # at rest the whole limit, either way
    axes[2].plot(c["t"], envelope, "C3:", lw=1.2,
                 label="DC servo: torque available in the direction of motion")
    axes[0].set(title="Fig. 11 — waist step of 0.9 rad on two drives (SMC + momentum DO)",
                ylabel="waist angle [rad]")
    axes[1].set(ylabel="speed [rad/s]")
    axes[1].text(0.6, no_load * 1.05, f"no-load speed {no_load:.2f} rad/s", color="C3",
                 fontsize=8, va="bottom", transform=axes[1].get_yaxis_transform())
    axes[2].set(xlabel="time [s]", ylabel="torque [N·m]", xlim=(0, 1.5))
    for ax in axes:
        ax.legend(fontsize=8, loc="best")
    fig.savefig(out / "fig11_drive_step.png")
    plt.close(fig)


POSE_TIMES_S = (0.0, 0.05, 0.1, 0.15, 0.25, 0.5)


def fig12(out: Path, run: JobResult, robot: Any) -> None:
    """The arm's pose along the Table 1 step (the measured q of ``run`` at ``POSE_TIMES_S``):
    the joints' origins from the model's forward kinematics, in 3D, base to wrist."""
    import pinocchio as pin
    model, data = robot.pin_model, robot.pin_model.createData()
    c = run.columns
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    colours = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(POSE_TIMES_S)))
    for t, colour in zip(POSE_TIMES_S, colours, strict=True):
        k = int(np.searchsorted(c["t"], t))
        pin.forwardKinematics(model, data, c["q"][k])
        points = np.array([np.zeros(3), *(data.oMi[j].translation
                                          for j in range(1, model.njoints))])
        ax.plot(points[:, 0], points[:, 1], points[:, 2], "-o", color=colour, lw=2, ms=4,
                label=f"t = {c['t'][k]:.2f} s")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]",
           title="Fig. 12 — the arm during the Table 1 step (SMC + momentum DO):\n"
                 "base, then each joint's origin, from the model at the measured q")
    ax.set_box_aspect((1, 1, 1))
    span = 0.45
    ax.set(xlim=(-span, span), ylim=(-span, span), zlim=(0, 2 * span))
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(out / "fig12_arm_poses.png")
    plt.close(fig)


def draw_all(out: Path, figs: dict[str, JobResult], runs: dict[tuple[str, str], JobResult],
             amplitude: np.ndarray) -> None:
    """All figures; ``amplitude`` [rad], shape (n,), is the table scenario's step per joint."""
    fig3(out, figs["fig3_smc_step_waist"], figs["fig3_sat"])
    fig_pair(out, "fig4_smc_ramp_sine.png",
             (figs["fig4a_smc_ramp_elbow"], 2, "Fig. 4(a) — SMC ramp, elbow"),
             (figs["fig4b_smc_sine_wrist"], 3, "Fig. 4(b) — SMC sine, wrist pitch"))
    fig5(out, figs["fig5_pbc_step_shoulder"])
    fig_pair(out, "fig6_pbc_sine_ramp.png",
             (figs["fig6a_pbc_sine_elbow"], 2, "Fig. 6(a) — PBC sine, elbow"),
             (figs["fig6b_pbc_ramp_wrist"], 3, "Fig. 6(b) — PBC ramp, wrist pitch"))
    fig8(out, runs)
    fig9(out, runs, amplitude)
