"""A realistic simulated hand-eye recording, written as a ROS 1 bag or a ROS 2 MCAP.

What a user records for a hand-eye calibration, with the mistakes' raw material:

* the arm: a UR5e-style chain on ``/tf`` at 200 Hz (``base_link -> shoulder_link ->
  upper_arm_link -> forearm_link -> wrist_1_link -> wrist_2_link -> wrist_3_link``, one
  TFMessage per instant as robot_state_publisher sends it) and ``/tf_static``
  (``wrist_3_link -> flange -> tool0``), joints moving smoothly (sums of sines of
  incommensurate frequencies, no periodicity within the recording);
* two cameras, both marker detectors (``geometry_msgs/PoseStamped``,
  ``header.frame_id`` = the camera's optical frame) at 30 Hz: eye-in-hand, a camera on the
  flange reporting a fixed target in the camera on ``/camera/target_pose``; eye-to-hand, a
  camera fixed in the cell reporting a marker on the gripper on
  ``/cell_camera/marker_pose``. Each is stamped by a camera clock :data:`CLOCK_OFFSET`
  behind the robot's (``--sync auto`` must find ``+0.035 s``), with noise (0.25 deg, 1 mm
  across and 3 mm along the optical axis), 8 % single dropped frames, three gaps of
  0.6-1.4 s (target lost) and :data:`N_OUTLIERS` gross detection errors.

Correct flags: eye-in-hand ``--a-frames base_link:tool0 --b-topic /camera/target_pose
--invert-b`` (X = camera in tool0); eye-to-hand ``--a-frames base_link:tool0 --invert-a
--b-topic /cell_camera/marker_pose --invert-b`` (X = cell camera in base_link).
:meth:`Recording.args` gives them (or any other inversions).

Use::

    from recordings import realistic_recording_log, simulate
    rec = realistic_recording_log(tmp_path / "run.bag", "bag")["eye_in_hand"]
    run_cli("solve", rec.path, rec.path, *rec.args())        # rec.X is the truth
    sim = simulate(seed=3)                                    # in memory, no log
    sim.hand, sim.cameras["eye_to_hand"].detections, sim.cameras["eye_to_hand"].X

Tests share the logs through the session fixtures in ``tests/conftest.py``
(``realistic_logs``, ``realistic_streams``). Writing one 45 s recording takes 2-5 s
(TF is serialized message by message), reading its TF back 2-4 s: share them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.stream import PoseStream
from axxb_cli.io.logwriters import DynamicTransform, StaticTransform, write_log

#: Seconds to add to the camera's stamps to put them on the robot's clock.
CLOCK_OFFSET = 0.035
DURATION = 45.0
TF_RATE = 200.0
CAMERA_RATE = 30.0
N_OUTLIERS = 5
#: The detection topic of each setup's camera (both are in every recording).
DETECTION_TOPICS = {"eye_in_hand": "/camera/target_pose", "eye_to_hand": "/cell_camera/marker_pose"}
CAMERA_FRAMES = {
    "eye_in_hand": "camera_color_optical_frame",
    "eye_to_hand": "cell_camera_optical_frame",
}
HAND_FRAMES = "base_link:tool0"
SETUPS = ("eye_in_hand", "eye_to_hand")
FORMATS = ("bag", "mcap")
START = 1_700_000_000.0  # epoch seconds, as recorders stamp

# UR5e standard DH parameters (metres, radians).
_DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
_DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
_DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
_LINKS = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
#: Nominal joints: the tool looks down at the table in front of the robot.
_Q0 = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
#: Joint motion amplitudes (rad): the wrists turn most, as in a calibration run.
_AMPLITUDE = np.array([0.25, 0.12, 0.18, 0.35, 0.35, 0.5])


@dataclass
class Recording:
    """One setup's streams of a written recording, and its truth.

    Attributes:
        path: the log (both setups' cameras are in it).
        fmt: ``bag`` or ``mcap``.
        setup: ``eye_in_hand`` or ``eye_to_hand``.
        X: the true X for the correct flags (:meth:`args`): camera in tool0 (eye-in-hand),
            camera in base_link (eye-to-hand).
        offset: the clock offset (seconds to add to the camera's stamps).
        hand: the true tool0-in-base_link poses at the TF stamps.
        detections: the detections as written (camera clock, noise, outliers).
        outlier_times: camera stamps of the gross detection errors.
    """

    path: Path
    fmt: str
    setup: str
    X: np.ndarray
    offset: float
    hand: PoseStream
    detections: PoseStream
    outlier_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def topic(self) -> str:
        return DETECTION_TOPICS[self.setup]

    @property
    def invert_a(self) -> bool:
        """The correct --invert-a: eye-to-hand only."""
        return self.setup == "eye_to_hand"

    @property
    def invert_b(self) -> bool:
        """The correct --invert-b: always (a detector reports the target in the camera)."""
        return True

    def args(self, invert_a: bool | None = None, invert_b: bool | None = None) -> list[str]:
        """``solve``'s stream flags; the inversions as given (default: the correct ones)."""
        ia = self.invert_a if invert_a is None else invert_a
        ib = self.invert_b if invert_b is None else invert_b
        out = ["--a-frames", HAND_FRAMES, "--b-topic", self.topic]
        return out + (["--invert-a"] if ia else []) + (["--invert-b"] if ib else [])


def _dh(theta: np.ndarray, d: float, a: float, alpha: float) -> np.ndarray:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha) for every theta: (n, 4, 4)."""
    n = theta.shape[0]
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros((n, 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2], T[:, 0, 3] = c, -s * ca, s * sa, a * c
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2], T[:, 1, 3] = s, c * ca, -c * sa, a * s
    T[:, 2, 1], T[:, 2, 2], T[:, 2, 3] = sa, ca, d
    T[:, 3, 3] = 1.0
    return T


def _joints(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(n, 6) smooth joint angles: two sines per joint, 0.02-0.09 Hz, random phases."""
    freq = rng.uniform(0.02, 0.09, size=(6, 2))
    phase = rng.uniform(0, 2 * np.pi, size=(6, 2))
    weight = rng.uniform(0.4, 1.0, size=(6, 2))
    tt = (t - t[0])[:, None, None]
    waves = (weight * np.sin(2 * np.pi * freq * tt + phase)).sum(axis=2) / weight.sum(axis=1)
    return _Q0 + _AMPLITUDE * waves


def _transform(rotvec: tuple[float, float, float], t: tuple[float, float, float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = t
    return out


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Pose of a camera (optical frame: z forward, y down) at ``eye`` looking at ``target``."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(-up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, z])
    out[:3, 3] = eye
    return out


def _detections(
    clean_of: Callable[[np.ndarray], np.ndarray],
    t_tf: np.ndarray,
    hand: np.ndarray,
    rng: np.random.Generator,
    duration: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(camera stamps, noisy detections, outlier stamps) of one camera at CAMERA_RATE."""
    t_true = START + 0.4 + np.arange(int((duration - 0.8) * CAMERA_RATE)) / CAMERA_RATE
    t_true = t_true + rng.normal(scale=0.0005, size=t_true.shape)  # exposure jitter
    keep = rng.random(t_true.shape[0]) > 0.08
    for _ in range(3):
        start = rng.uniform(t_true[0] + 5, t_true[-1] - 5)
        keep &= ~((t_true > start) & (t_true < start + rng.uniform(0.6, 1.4)))
    t_true = t_true[keep]
    clean = clean_of(interpolate_poses(t_tf, hand, t_true))
    noisy = clean.copy()
    rot_noise = Rotation.from_rotvec(rng.normal(scale=np.radians(0.25), size=(len(t_true), 3)))
    noisy[:, :3, :3] = clean[:, :3, :3] @ rot_noise.as_matrix()
    noisy[:, :3, 3] += rng.normal(size=(len(t_true), 3)) * np.array([0.001, 0.001, 0.003])
    bad = np.sort(rng.choice(np.arange(20, len(t_true) - 20), size=N_OUTLIERS, replace=False))
    for k in bad:
        flip = Rotation.from_rotvec(rng.normal(size=3) * 0.5).as_matrix()
        noisy[k, :3, :3] = flip @ noisy[k, :3, :3]
        noisy[k, :3, 3] += rng.normal(size=3) * 0.06
    t_camera = t_true - CLOCK_OFFSET
    return t_camera, noisy, t_camera[bad]


@dataclass
class Camera:
    """One camera's detections (as written: camera clock, noise, outliers) and its X."""

    detections: PoseStream
    X: np.ndarray
    outlier_times: np.ndarray


@dataclass
class Simulated:
    """A recording in memory (:func:`simulate`).

    Attributes:
        hand: the true tool0-in-base_link poses at the TF stamps (``hand.t``).
        edges: the six joint edges' poses (``_LINKS[k] -> _LINKS[k + 1]``) at ``hand.t``.
        static: the static edges (parent, child, pose).
        cameras: per setup, the :class:`Camera`.
    """

    hand: PoseStream
    edges: list[np.ndarray]
    static: list[tuple[str, str, np.ndarray]]
    cameras: dict[str, Camera]


def simulate(seed: int = 0, duration: float = DURATION) -> Simulated:
    """The recording's streams and truth in memory (see the module docstring)."""
    rng = np.random.default_rng(seed)
    t_tf = START + np.arange(int(duration * TF_RATE)) / TF_RATE
    q = _joints(t_tf, rng)
    edges = [_dh(q[:, k], _DH_D[k], _DH_A[k], _DH_ALPHA[k]) for k in range(6)]
    wrist_flange = np.eye(4)
    flange_tool0 = np.eye(4)
    wrist_flange[:3, :3] = Rotation.from_euler("xyz", [-np.pi / 2, -np.pi / 2, 0]).as_matrix()
    flange_tool0[:3, :3] = Rotation.from_euler("xyz", [np.pi / 2, 0, np.pi / 2]).as_matrix()
    hand = edges[0]
    for edge in edges[1:]:
        hand = hand @ edge
    hand = hand @ wrist_flange @ flange_tool0  # T_base_link_tool0
    nominal = hand[len(hand) // 2]
    # eye-in-hand: a camera on the flange, 6 cm off axis, looking at a fixed target
    X = _transform((0.05, -0.17, 1.62), (0.035, -0.062, 0.048))  # camera in tool0
    target = nominal @ X @ _transform((0.0, 0.0, 0.3), (0.02, -0.01, 0.45))

    def target_in_camera(hand_at: np.ndarray) -> np.ndarray:
        return se3.inverse(hand_at @ X) @ target  # (T_base_tool0 X)^-1 T_base_target

    # eye-to-hand: a camera fixed in the cell, looking at a marker on the gripper
    marker = _transform((0.1, -0.05, 0.2), (0.0, 0.02, 0.04))  # marker in tool0
    at = (nominal @ marker)[:3, 3]
    camera = _look_at(at + np.array([0.45, 0.55, 0.35]), at, np.array([0.0, 0.0, 1.0]))

    def marker_in_camera(hand_at: np.ndarray) -> np.ndarray:
        return se3.inverse(camera) @ hand_at @ marker  # T_base_camera^-1 T_base_tool0 ...

    cameras = {}
    for setup, truth, clean_of in (
        ("eye_in_hand", X, target_in_camera),
        ("eye_to_hand", camera, marker_in_camera),
    ):
        t_camera, noisy, outliers = _detections(clean_of, t_tf, hand, rng, duration)
        detections = PoseStream(t_camera, noisy, frame_id=CAMERA_FRAMES[setup])
        cameras[setup] = Camera(detections, truth, outliers)
    return Simulated(
        hand=PoseStream(t_tf, hand, frame_id="base_link", child_frame_id="tool0"),
        edges=edges,
        static=[("wrist_3_link", "flange", wrist_flange), ("flange", "tool0", flange_tool0)],
        cameras=cameras,
    )


def _write(path: Path, fmt: str, sim: Simulated, setups: tuple[str, ...]) -> dict[str, Recording]:
    """Write the arm's TF and the ``setups``' detection topics as ``fmt``."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: choose one of {FORMATS}")
    t_tf = sim.hand.t
    dynamic = [
        DynamicTransform(_LINKS[k], _LINKS[k + 1], PoseStream(t_tf, sim.edges[k])) for k in range(6)
    ]
    write_log(
        path,
        {DETECTION_TOPICS[name]: sim.cameras[name].detections for name in setups},
        fmt,
        frame_id={DETECTION_TOPICS[name]: CAMERA_FRAMES[name] for name in setups},
        tf=dynamic,
        tf_static=[StaticTransform(p, c, pose) for p, c, pose in sim.static],
    )
    return {
        name: Recording(
            path=path,
            fmt=fmt,
            setup=name,
            X=sim.cameras[name].X,
            offset=CLOCK_OFFSET,
            hand=sim.hand,
            detections=sim.cameras[name].detections,
            outlier_times=sim.cameras[name].outlier_times,
        )
        for name in setups
    }


def realistic_recording_log(
    path: str | Path, fmt: str = "bag", seed: int = 0, duration: float = DURATION
) -> dict[str, Recording]:
    """Simulate a recording (:func:`simulate`) and write it as ``fmt`` (bag or mcap).

    Returns the two setups' :class:`Recording` (keys ``eye_in_hand``, ``eye_to_hand``),
    which share the log and the arm's TF.
    """
    return _write(Path(path), fmt, simulate(seed, duration), SETUPS)


def single_topic_log(path: str | Path, fmt: str = "bag", seed: int = 0) -> Recording:
    """A short (20 s) recording with /tf and only the eye-in-hand detection topic.

    The log where forgetting ``--a-frames`` makes the reader take the one pose topic for
    both A and B (the same-source mistake).
    """
    return _write(Path(path), fmt, simulate(seed, 20.0), ("eye_in_hand",))["eye_in_hand"]
