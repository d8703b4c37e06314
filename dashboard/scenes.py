"""3D views of the devices, drawn from their telemetry at the frame rate.

Each scene repeats the geometry of the device's MJCF model (named below), so the dashboard
needs no MuJoCo: the station sends angles, the dashboard draws links.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import rerun as rr

from protocols import TelemetryHeader

__all__ = ["log_device_scene", "log_static_scene", "theradrive_arm_points_m"]

# devices/theradrive/theradrive.xml: crank radius, shoulder position, upper arm and forearm.
_CRANK_RADIUS_M = 0.2
_SHOULDER_M = np.array([-0.30, -0.20])
_UPPER_ARM_M = 0.25
_FOREARM_M = 0.35


def _handle_m(angle_rad: float) -> np.ndarray:
    # 0 rad = crank pointing straight up (+y), handle at r(-sin q, cos q) (seed 004 §3.2).
    return _CRANK_RADIUS_M * np.array([-np.sin(angle_rad), np.cos(angle_rad)])


def theradrive_arm_points_m(crank_angle_rad: float) -> np.ndarray:
    """Shoulder, elbow and hand in the crank plane (3 x 2 points); elbow away from the crank."""
    hand = _handle_m(crank_angle_rad)
    reach = hand - _SHOULDER_M
    d = float(np.hypot(*reach))
    d = min(max(d, abs(_UPPER_ARM_M - _FOREARM_M) + 1e-9), _UPPER_ARM_M + _FOREARM_M - 1e-9)
    along = (_UPPER_ARM_M**2 - _FOREARM_M**2 + d**2) / (2 * d)
    side = np.sqrt(max(_UPPER_ARM_M**2 - along**2, 0.0))
    unit = reach / d
    normal = np.array([unit[1], -unit[0]])
    elbow = _SHOULDER_M + along * unit + side * normal
    return np.stack([_SHOULDER_M, elbow, hand])


def _in_plane(points_2d: np.ndarray) -> np.ndarray:
    flat = np.zeros((len(points_2d), 3))
    flat[:, :2] = points_2d
    return flat


def _theradrive(header: TelemetryHeader, row: np.ndarray, base: str, rec) -> None:  # type: ignore[no-untyped-def]
    channels = header.channels
    if "crank_angle_rad" not in channels:
        return
    angle = float(row[channels.index("crank_angle_rad")])
    crank = _in_plane(np.stack([np.zeros(2), _handle_m(angle)]))
    arm = _in_plane(theradrive_arm_points_m(angle))
    rr.log(
        f"{base}/crank", rr.LineStrips3D([crank], radii=0.008, colors=[30, 110, 220]), recording=rec
    )
    rr.log(
        f"{base}/arm", rr.LineStrips3D([arm], radii=0.014, colors=[225, 170, 120]), recording=rec
    )
    if "desired_angle_rad" in channels:
        target = _in_plane(_handle_m(float(row[channels.index("desired_angle_rad")]))[None])
        rr.log(
            f"{base}/target", rr.Points3D(target, radii=0.02, colors=[40, 200, 80]), recording=rec
        )


def _theradrive_static(base: str, rec) -> None:  # type: ignore[no-untyped-def]
    """The workspace arc (270 deg between the mechanical stops), crank axis and shoulder."""
    arc = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 91)
    points = _in_plane(_CRANK_RADIUS_M * np.stack([-np.sin(arc), np.cos(arc)], axis=1))
    rr.log(
        f"{base}/workspace",
        rr.LineStrips3D([points], radii=0.002, colors=[160, 160, 160]),
        static=True,
        recording=rec,
    )
    rr.log(
        f"{base}/joints",
        rr.Points3D(
            _in_plane(np.stack([np.zeros(2), _SHOULDER_M])),
            radii=0.012,
            colors=[90, 90, 90],
            labels=["crank axis", "shoulder"],
        ),
        static=True,
        recording=rec,
    )


def _channel(header: TelemetryHeader, row: np.ndarray, *names: str) -> list[float] | None:
    """The values of `names` in a row, or None if the device does not send them all."""
    if not all(n in header.channels for n in names):
        return None
    return [float(row[header.channels.index(n)]) for n in names]


def _pneu_wrex(header: TelemetryHeader, row: np.ndarray, base: str, rec) -> None:  # type: ignore[no-untyped-def]
    """Hand and target in the shoulder frame of seed 002 Fig. 3; the line is shoulder-hand."""
    hand = _channel(header, row, "x_m", "y_m", "z_m")
    target = _channel(header, row, "xd_m", "yd_m", "zd_m")
    if hand is None:
        return
    rr.log(
        f"{base}/arm",
        rr.LineStrips3D([[[0, 0, 0], hand]], radii=0.012, colors=[225, 170, 120]),
        recording=rec,
    )
    rr.log(f"{base}/hand", rr.Points3D([hand], radii=0.02, colors=[30, 110, 220]), recording=rec)
    if target is not None:
        rr.log(
            f"{base}/target",
            rr.Points3D([target], radii=0.0125, colors=[40, 200, 80]),
            recording=rec,
        )


def _adapt_wrist(header: TelemetryHeader, row: np.ndarray, base: str, rec) -> None:  # type: ignore[no-untyped-def]
    """The tool on the wrist: its axis rolled by the task angle, at the lift's height.

    Beside it, the live (angle, velocity, torque) state: it runs over the learned task model's
    surface (Fig. 8-9 of seed 000), so its trail shows that surface being rendered.
    """
    state = _channel(header, row, "lift_m", "roll_rad", "roll_velocity_rad_s", "hand_torque_nm")
    if state is None:
        return
    lift, roll, velocity, torque = state
    handle = [0.08 * np.cos(roll), 0.08 * np.sin(roll), lift]
    rr.log(
        f"{base}/tool",
        rr.LineStrips3D([[[0, 0, lift], handle]], radii=0.01, colors=[200, 90, 60]),
        recording=rec,
    )
    rr.log(
        f"{base}/column",
        rr.LineStrips3D([[[0, 0, 0], [0, 0, lift]]], radii=0.015, colors=[120, 120, 120]),
        recording=rec,
    )
    rr.log(
        f"stations/{base.split('/')[1]}/model_trajectory",
        rr.Points3D([[roll, velocity, torque]], radii=0.01, colors=[30, 110, 220]),
        recording=rec,
    )


_SCENES: dict[str, Callable[..., None]] = {
    "theradrive": _theradrive,
    "pneu_wrex": _pneu_wrex,
    "adapt_wrist": _adapt_wrist,
}
_STATIC_SCENES: dict[str, Callable[..., None]] = {"theradrive": _theradrive_static}


def log_device_scene(
    device_kind: str, header: TelemetryHeader, row: np.ndarray, station_id: str, rec
) -> None:  # type: ignore[no-untyped-def]
    """Draw the device of `device_kind` as the latest telemetry row has it (if we can)."""
    scene = _SCENES.get(device_kind)
    if scene is not None:
        scene(header, row, f"stations/{station_id}/device", rec)


def log_static_scene(device_kind: str, station_id: str, rec) -> None:  # type: ignore[no-untyped-def]
    """Draw what does not move (once per station)."""
    scene = _STATIC_SCENES.get(device_kind)
    if scene is not None:
        scene(f"stations/{station_id}/device", rec)
