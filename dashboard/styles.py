"""How each signal looks: one colour and one legend name per telemetry channel."""

from __future__ import annotations

__all__ = ["series_style"]

# Targets grey, device blue, patient red, controller internals warm.
_STYLES: dict[str, tuple[tuple[int, int, int], str]] = {
    "desired_angle_rad": ((140, 140, 140), "target angle"),
    "crank_angle_rad": ((30, 110, 220), "crank angle"),
    "tracking_error_rad": ((230, 120, 30), "tracking error"),
    "patient_tangential_force_n": ((210, 50, 50), "patient force"),
    "patient_radial_force_n": ((240, 150, 150), "patient radial force"),
    "commanded_force_n": ((30, 110, 220), "commanded robot force"),
    "motor_current_a": ((90, 60, 200), "motor current"),
    "stiffness_at_ee_nm_per_rad": ((200, 90, 60), "stiffness at the hand"),
    "workspace_mean_stiffness_nm_per_rad": ((120, 60, 160), "workspace mean stiffness"),
    "rms_error_3s_rad": ((40, 160, 90), "RMS error, last 3 s"),
    "limiter_torque_nm": ((120, 120, 40), "torque limiter"),
    # Pneu-WREX: hand (blue) against target (grey), per axis; robot force; patient effort.
    "x_m": ((30, 110, 220), "hand x"),
    "xd_m": ((140, 140, 140), "target x"),
    "z_m": ((20, 60, 160), "hand z"),
    "zd_m": ((90, 90, 90), "target z"),
    "fz_n": ((200, 90, 60), "robot force z"),
    "fz_cmd_n": ((240, 160, 120), "commanded force z"),
    "human_fz_n": ((210, 50, 50), "patient force z"),
    # ADAPT: the task angle against the model's desired trajectory; hand torque, push force.
    "roll_rad": ((30, 110, 220), "tool angle"),
    "desired_angle_rad_adapt": ((140, 140, 140), "desired angle"),
    "hand_torque_nm": ((210, 50, 50), "hand torque"),
    "push_force_n": ((210, 50, 50), "push force"),
    "roll_current_a": ((90, 60, 200), "roll motor current"),
}
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]


def series_style(channel: str) -> tuple[tuple[int, int, int], str]:
    """Colour and legend name of a channel (a stable palette colour for unknown ones)."""
    if channel in _STYLES:
        return _STYLES[channel]
    return _PALETTE[sum(map(ord, channel)) % len(_PALETTE)], channel.replace("_", " ")
