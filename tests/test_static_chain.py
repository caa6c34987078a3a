"""A TF chain of /tf_static edges only, given as a stream: the error says it is static."""

from __future__ import annotations

from typing import Any

from recordings import HAND_FRAMES
from reliability_common import run_cli


def test_a_static_chain_is_named_static(realistic_logs: dict[str, Any]) -> None:
    path = realistic_logs["bag"]["eye_in_hand"].path
    result = run_cli("solve", path, "--a-frames", HAND_FRAMES, "--b-frames", "flange:tool0")
    assert result.exit_code == 1
    text = result.stderr
    assert "flange:tool0" in text and "every edge of this TF chain is static" in text
    assert f"axxb inspect {path}" in text
    assert "Traceback" not in text


def test_reversed_hand_frames_are_named(realistic_logs: dict[str, Any]) -> None:
    """``--a-frames tool0:base_link``: unusable, and the fix named is the frames' order."""
    rec = realistic_logs["bag"]["eye_in_hand"]
    parent, child = HAND_FRAMES.split(":")
    args = rec.args()
    args[args.index("--a-frames") + 1] = f"{child}:{parent}"
    result = run_cli("solve", rec.path, *args, "--bootstrap", "0", "--format", "json")
    assert result.exit_code == 3, result.stderr
    assert f"give --a-frames {HAND_FRAMES} (a_frames='{HAND_FRAMES}') instead" in result.stderr
    correct = run_cli("solve", rec.path, *rec.args(), "--bootstrap", "0", "--format", "json")
    assert correct.exit_code == 0 and "look reversed" not in correct.stderr
