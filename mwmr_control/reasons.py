"""Reason codes: every decision of the safety layer, the controller and the observer has one.

A code is a short lower-case string (it goes into diagnostics, the per-step
``mpc/status`` topic, metrics.json and logs). :data:`REASONS` holds what each
code means and what the software does about it; the README's table is
generated from it (``python -m mwmr_control.reasons``).

Pure Python: no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReasonInfo:
    """What a reason code means and what happens."""

    meaning: str
    action: str
    level: str  # "ok", "warn" or "error"


REASONS: dict[str, ReasonInfo] = {}


def _add(code: str, meaning: str, action: str, level: str) -> str:
    REASONS[code] = ReasonInfo(meaning, action, level)
    return code


# ----------------------------------------------------------- command decisions
OK = _add("ok", "tracking, disturbance estimate fed forward", "command sent", "ok")
UNCOMPENSATED = _add("uncompensated", "tracking without the estimate (use_estimate false, or the estimate is "
                     "missing, stale or rejected)", "plain MPC command sent", "warn")
WAITING_ODOMETRY = _add("waiting_odometry", "no accepted odometry yet", "zero wheels", "warn")
ODOM_STALE = _add("odom_stale", "no accepted odometry for longer than odom_timeout_s", "brake to zero", "error")
WAITING_REFERENCE = _add("waiting_reference", "no accepted reference yet", "brake to zero", "warn")
REFERENCE_STALE = _add("reference_stale", "no accepted reference for longer than reference_timeout_s, or the "
                       "horizon has run out", "brake to zero", "error")
SOLVER_FAILED = _add("solver_failed", "OSQP did not return a solution (the problem is rebuilt from scratch "
                     "for the next step)", "brake to zero, ERROR until a solve succeeds", "error")
COMMAND_NON_FINITE = _add("command_non_finite", "the controller produced a non-finite command", "brake to zero, "
                          "controller reset", "error")
EMERGENCY_STOP = _add("emergency_stop", "emergency stop engaged (emergency_stop topic true, or enable(false))",
                      "brake to zero until enable(true)", "error")
INACTIVE = _add("inactive", "lifecycle state is not active", "zeros (or nothing, per inactive_output)", "warn")
SHUTDOWN = _add("shutdown", "the node is leaving (SIGINT, SIGTERM, shutdown, deactivation)", "zero on every command "
                "output", "warn")
EXCEPTION = _add("exception", "an unexpected exception in a callback", "brake to zero, message dropped, node keeps "
                 "running", "error")
REPEATED_SAMPLE = _add("repeated_sample", "no new odometry was delivered this period (a delay of T or more)",
                       "the last command again, at most odom_timeout_s (then brake as odom_stale); a brake goes "
                       "on braking (lockstep and batch runs)", "warn")
ANOTHER_PUBLISHER = _add("another_publisher", "another node publishes on the wheel command topic", "warning in "
                         "diagnostics", "warn")
RELOCALISED = _add("relocalised", "odometry jumped and then stayed consistent (e.g. a localisation correction)",
                   "new pose track accepted, observer restarted", "warn")

# ------------------------------------------------------------- input checks
_INPUTS = {"odom": "odometry", "reference": "reference trajectory", "estimate": "disturbance estimate",
           "wheels": "wheel speeds (JointState)"}
_INPUT_ACTIONS = {"odom": "message rejected; brake this period", "reference": "message rejected; the last "
                  "accepted reference is used until reference_timeout_s", "estimate": "message rejected; "
                  "uncompensated until a valid estimate", "wheels": "message rejected; the observer skips samples "
                  "until valid wheel speeds arrive"}


def _input_reasons(kind: str) -> None:
    what, action = _INPUTS[kind], _INPUT_ACTIONS[kind]
    _add(f"{kind}_non_finite", f"{what} holds NaN or inf", action, "error")
    _add(f"{kind}_frame", f"{what} in another frame than configured (odom_frame / base_frame)", action, "error")
    _add(f"{kind}_stamp_zero", f"{what} stamped 0", action, "error")
    _add(f"{kind}_stamp_future", f"{what} stamped ahead of now by more than stamp_future_tolerance_s", action,
         "error")
    _add(f"{kind}_stamp_old", f"{what} stamped older than its timeout", action, "error")
    _add(f"{kind}_frozen", f"{what} with the same stamp as the previous one (a frozen source re-sending)", action,
         "error")
    _add(f"{kind}_stamp_backwards", f"{what} stamped before the previous one", action, "error")
    _add(f"{kind}_implausible", f"{what} beyond what this robot can do (see the gate's limits)", action, "error")


for _kind in _INPUTS:
    _input_reasons(_kind)

ODOM_QUATERNION = _add("odom_quaternion", "odometry orientation is not a unit quaternion (norm off by more than "
                       "quaternion_norm_tolerance)", _INPUT_ACTIONS["odom"], "error")
ODOM_MALFORMED = _add("odom_malformed", "odometry bytes that do not decode as nav_msgs/Odometry",
                      _INPUT_ACTIONS["odom"], "error")
ODOM_JUMP = _add("odom_jump", "odometry pose moved further than the base can in the elapsed time (plus "
                 "pose_jump_margin_m)", _INPUT_ACTIONS["odom"], "error")
REFERENCE_MALFORMED = _add("reference_malformed", "reference bytes that do not decode as "
                           "trajectory_msgs/MultiDOFJointTrajectory", _INPUT_ACTIONS["reference"], "error")
ESTIMATE_MALFORMED = _add("estimate_malformed", "estimate bytes that do not decode as geometry_msgs/TwistStamped",
                          _INPUT_ACTIONS["estimate"], "error")
REFERENCE_EMPTY = _add("reference_empty", "reference without points, or a point without a transform",
                       _INPUT_ACTIONS["reference"], "error")
REFERENCE_QUATERNION = _add("reference_quaternion", "a reference orientation is not a unit quaternion",
                            _INPUT_ACTIONS["reference"], "error")
REFERENCE_TIME = _add("reference_time_from_start", "time_from_start not strictly increasing from >= 0, or points "
                      "further apart than max_reference_spacing_s", _INPUT_ACTIONS["reference"], "error")
WHEELS_MALFORMED = _add("wheels_malformed", "wheel speed bytes that do not decode as sensor_msgs/JointState",
                        _INPUT_ACTIONS["wheels"], "error")
WHEELS_JOINTS = _add("wheels_joint_names", "JointState lacks a wheel, names a joint twice or has fewer values "
                     "than names", _INPUT_ACTIONS["wheels"], "error")
WHEELS_STALE = _add("wheels_stale", "no accepted wheel speeds for longer than wheel_timeout_s", "no estimate "
                    "published (the MPC runs uncompensated)", "warn")

# ------------------------------------------------------------------ observer
OBSERVER_FIRST_SAMPLE = _add("observer_first_sample", "first odometry: the observer starts at the measured pose",
                             "estimate 0", "ok")
OBSERVER_GAP = _add("observer_gap", "odometry gap longer than max_gap_s", "observer restarted", "warn")
OBSERVER_CLOCK_BACK = _add("observer_clock_back", "the clock went backwards (a new simulation or a replay)",
                           "observer restarted at the new time", "warn")
OBSERVER_RESET_DIVERGENCE = _add("observer_reset_divergence", "the observer's state or estimate became "
                                 "non-finite or implausible", "observer restarted from the measured pose", "error")
OBSERVER_RESET_JUMP = _add("observer_reset_jump", "the observer's innovation exceeded reset_jump_m / reset_jump_rad "
                           "(a pose jump, a large initial error)", "z_hat re-anchored on the measurement, the "
                           "estimate kept", "warn")
ESTIMATE_CAPPED = _add("estimate_capped", "an estimate axis beyond what the wheels can compensate "
                       "(estimate_limit_wheel_speed_rad_s) or estimate_limit", "clipped to the limit", "warn")
OBSERVER_GAIN_LIMITED = _add("observer_gain_limited", "the correction gain L(s)/s reached max_loop_gain / T",
                             "scaled down, adaptation frozen while it lasts", "warn")
OBSERVER_INPUT_REJECTED = _add("observer_input_rejected", "the observer was handed a non-finite pose or wheel "
                               "speeds, or dt <= 0", "sample skipped", "error")


def level_of(code: str) -> str:
    """``ok``, ``warn`` or ``error`` for a code (unknown codes count as errors)."""
    info = REASONS.get(code)
    return info.level if info is not None else "error"


def markdown_table() -> str:
    """The README's table of every reason code."""
    lines = ["| code | meaning | what happens | level |", "|---|---|---|---|"]
    for code, info in REASONS.items():
        lines.append(f"| `{code}` | {info.meaning} | {info.action} | {info.level} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table())
