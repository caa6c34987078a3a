"""``sync="off"`` on streams whose clocks differ: the answer is doubtful and says why.

The realistic recording (:mod:`recordings`) has a 35 ms clock offset; with the offset
left in place X is several times its noise off, while the time-aligned pair residual
changes little, so only the offset estimate tells.
"""

from __future__ import annotations

from typing import Any

from recordings import CLOCK_OFFSET

from axxb_cli import calibrate
from axxb_cli.core.metrics import transform_difference


def _eye_in_hand(realistic_streams: dict[str, Any]) -> tuple[Any, Any]:
    streams = realistic_streams["bag"]
    return streams["hand"], streams["eye_in_hand"]


def test_a_clock_offset_left_in_place_is_named(
    realistic_streams: dict[str, Any], realistic_logs: dict[str, Any]
) -> None:
    hand, eye = _eye_in_hand(realistic_streams)
    truth = realistic_logs["bag"]["eye_in_hand"].X
    cal = calibrate(hand, eye, invert_b=True, sync="off", bootstrap=0)
    assert cal.verdict == "doubtful"
    (warning,) = [w for w in cal.warnings if "the clocks seem to differ" in w]
    assert "--sync off" in warning and "time_offset=" in warning
    # the offset it names is the recording's, to a fraction of the camera's period
    named = float(warning.split("time_offset=")[1].rstrip(")"))
    assert abs(named - CLOCK_OFFSET) < 0.01, warning
    # and the answer with the default sync is the better one
    synced = calibrate(hand, eye, invert_b=True, bootstrap=0)
    assert not [w for w in synced.warnings if "the clocks seem to differ" in w]
    off_err = transform_difference(cal.X, truth)[0]
    synced_err = transform_difference(synced.X, truth)[0]
    assert synced_err < off_err / 2, (synced_err, off_err)


def test_the_right_time_offset_with_sync_off_is_quiet(realistic_streams: dict[str, Any]) -> None:
    hand, eye = _eye_in_hand(realistic_streams)
    cal = calibrate(hand, eye, invert_b=True, sync="off", time_offset=CLOCK_OFFSET, bootstrap=0)
    assert not [w for w in cal.warnings if "the clocks seem to differ" in w]
    assert cal.verdict == "ok", cal.findings
