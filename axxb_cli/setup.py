"""The rig in words: ``setup`` and ``b_measures`` -> the inversions, and what X and Y are.

docs/conventions.md: stream A gives the pose of body a in frame F_a, stream B the pose of
body b in frame F_b; a and b are rigidly attached, and so are F_a and F_b; then X is the
pose of b in a, and Y = P X Q^-1 (constant) is the pose of F_b in F_a.

* ``eye-in-hand`` (camera on the gripper): A = T_base_hand as recorded; B must be the
  camera in the target, T_target_camera. X = T_hand_camera, Y = T_base_target.
* ``eye-to-hand`` (camera fixed, target on the gripper): A inverted, T_hand_base (body:
  the base); B must be the camera in the target (on the hand), T_target_camera.
  X = T_base_camera, Y = T_hand_target.

``b_measures``: ``eye`` when B already holds the camera's pose in the target / world
frame (SLAM, a tracker on the camera), ``target`` when it holds the target in the camera,
as a marker detector reports it (then B is inverted).

Imports nothing heavy (read by :mod:`axxb_cli.options`).
"""

from __future__ import annotations

from collections.abc import Mapping

SETUPS = ("eye-in-hand", "eye-to-hand")
B_MEASURES = ("eye", "target")


def inversions(setup: str, b_measures: str) -> tuple[bool, bool]:
    """(invert_a, invert_b) for a setup and what B measures."""
    if setup not in SETUPS:
        raise ValueError(setup)
    if b_measures not in B_MEASURES:
        raise ValueError(b_measures)
    return setup == "eye-to-hand", b_measures == "target"


def _name(value: str | None, fallback: str) -> str:
    return value if value else fallback


def _paren(value: str | None) -> str:
    return f" ({value})" if value else ""


def _pose_text(
    body: str,
    body_frame: str | None,
    body_symbol: str,
    parent: str,
    parent_frame: str | None,
    parent_symbol: str,
) -> str:
    """``pose of <body> (<frame>) in <parent> (<frame>): T_<parent>_<body>``, each symbol
    the frame's name when known."""
    return (
        f"pose of {body}{_paren(body_frame)} in {parent}{_paren(parent_frame)}: "
        f"T_{_name(parent_frame, parent_symbol)}_{_name(body_frame, body_symbol)}"
    )


def describe(
    frames: Mapping[str, str | None],
    setup: str | None = None,
    b_measures: str | None = None,
) -> dict[str, str]:
    """What X and Y are, in words with frame names (the output's ``meaning``).

    ``frames``: :func:`axxb_cli.pipeline.frame_names` (``hand``, ``eye``, ``a_reference``,
    ``b_reference``: the streams' bodies and frames after the inversions).
    """
    hand = frames.get("hand")
    eye = frames.get("eye")
    a_ref = frames.get("a_reference")
    b_ref = frames.get("b_reference")
    out: dict[str, str] = {}
    if setup is not None:
        out["setup"] = setup
    if b_measures is not None:
        out["b_measures"] = b_measures
    if setup == "eye-in-hand":
        out["X"] = _pose_text("the camera", eye, "camera", "the hand", hand, "hand")
        out["Y"] = _pose_text("the target", b_ref, "target", "the robot base", a_ref, "base")
    elif setup == "eye-to-hand":
        out["X"] = _pose_text("the camera", eye, "camera", "the robot base", hand, "base")
        out["Y"] = _pose_text("the target", b_ref, "target", "the hand", a_ref, "hand")
    else:
        out["X"] = _pose_text("B's body", eye, "eye", "A's body", hand, "hand")
        out["Y"] = f"pose of B's frame{_paren(b_ref)} in A's frame{_paren(a_ref)}: Y = P X Q^-1"
    return out
