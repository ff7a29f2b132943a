"""Every ``stop_reason`` a run can end with, what it guards and what the stop does (summary.json,
docs/safety.md; a test checks the two agree). No imports: the CLI reads it at start-up."""

from __future__ import annotations

# reason → (what it guards against, exit code)
STOP_REASONS: dict[str, tuple[str, int]] = {
    "completed": ("the run ran its duration", 0),
    "interrupted": ("Ctrl-C (SIGINT): the user's own stop", 130),
    "terminated": ("SIGTERM or SIGHUP: a supervisor or a closed terminal ended the process", 143),
    "joint_limit": ("a joint outside its soft limits, or predicted to leave them within one "
                    "period", 3),
    "velocity_limit": ("a joint faster than its velocity limit, or a step between two samples "
                       "only an encoder glitch makes", 3),
    "tracking_error": ("|q_d − q| beyond the tracking-error limit: the arm is not following", 3),
    "collision": ("the observer's disturbance estimate beyond collision_threshold_nm on a "
                  "joint, or the collision residual beyond collision_residual_nm "
                  "(collision_residual_transient_nm in a transient)", 3),
    "nonfinite": ("a NaN or infinite measurement or command, or a device clock going "
                  "backwards", 3),
    "overrun": ("real time lost: one stall past max_stall_s, too many late periods in a row, "
                "or too large a share of late periods", 3),
    "device_fault": ("the device reports a fault (watchdog, over-current, driver) or refuses a "
                     "command", 3),
    "link_lost": ("replies missing (max_missed in a row) or the port gone", 3),
    "estop": ("the dashboard's emergency stop", 3),
    "ui_lost": ("the dashboard went away while the arm was enabled: its process died (the "
                "pipe closed) or it stopped answering (no heartbeat)", 3),
    "gripper": ("the gripper was not closed on the object (its grasp force) or open within a "
                "waypoint's gripper_timeout_s: nothing to grasp, or something in the way", 3),
    "latched": ("a previous stop is latched and was not reset", 3),
}

# the stop is a damped hold with gravity compensation, then disable — except when the arm can
# no longer be commanded or measured, or the user asked for the outputs off at once
DISABLE_AT_ONCE = frozenset({"device_fault", "link_lost", "estop", "latched"})
# the user's own stops (and a completed run) do not latch
UNLATCHED = frozenset({"completed", "interrupted", "terminated"})
# latched by the device itself (its fault bits; its watchdog when the host falls silent): the
# host keeps no latch of its own for them, ClearFault (autarep run --clear-faults) is the reset
DEVICE_LATCHED = frozenset({"device_fault", "link_lost"})
