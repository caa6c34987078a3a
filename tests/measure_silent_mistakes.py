"""Measurements behind the thresholds of the orientation and sync-ambiguity checks.

Not a test (pytest does not collect it); run from the repository root:

    python tests/measure_silent_mistakes.py orientation 0 10   # MISTAKE_RATIO
    python tests/measure_silent_mistakes.py ambiguity 0 6      # AMBIGUITY_RESIDUAL_RATIO
    python tests/measure_silent_mistakes.py quat 0 6           # QUAT_MISTAKE_RATIO

``orientation``: per seed and setup of :mod:`recordings` (45 s, outliers kept, B put on A's
clock by the true offset), the four choices' median pair residuals with the correct flags
and with ``--invert-b`` forgotten, and the given/best-other ratio of each.
``ambiguity``: ``calibrate()`` with the correct flags; the correlation's peak and second
peak, and how much worse the second pairs the streams.
``quat``: ``calibrate()`` with the correct flags on CSV-like streams, as recorded and with A's
or B's quaternions stored w x y z but read x y z w; the readings' relative translation
residuals (as read, best other) and their ratio.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from recordings import CLOCK_OFFSET, SETUPS, simulate

from axxb_cli import calibrate
from axxb_cli.core import se3, sync
from axxb_cli.core.orientation import check_orientation
from axxb_cli.core.stream import PoseStream


def orientation(seeds: range) -> None:
    for seed in seeds:
        data = simulate(seed)
        hand = data.hand
        for setup in SETUPS:
            b = sync.shift_stream(data.cameras[setup].detections, CLOCK_OFFSET)
            a = PoseStream(hand.t, se3.inverse(hand.poses)) if setup == "eye_to_hand" else hand
            right = check_orientation(a, PoseStream(b.t, se3.inverse(b.poses)), 0.015)
            wrong = check_orientation(a, b, 0.015)
            print(
                f"seed {seed} {setup:11s} right {math.degrees(right.given):.3f} deg "
                f"(ratio {right.given / right.best_other:.3f}, flagged {right.mistaken}) | "
                f"forgotten {math.degrees(wrong.given):.2f} deg "
                f"(ratio {wrong.given / wrong.best_other:.1f}, flagged {wrong.mistaken})"
            )


def ambiguity(seeds: range) -> None:
    for seed in seeds:
        data = simulate(seed)
        for setup in SETUPS:
            cal = calibrate(
                data.hand,
                data.cameras[setup].detections,
                invert_a=setup == "eye_to_hand",
                invert_b=True,
                bootstrap=0,
            )
            s = cal.sync or {}
            second = s.get("second_residual_rad")
            ratio = "-" if second is None else f"{second / s['residual_rad']:.2f}"
            print(
                f"seed {seed} {setup:11s} offset {s['offset_s']:+.4f} s, correlation "
                f"{s['correlation']:.3f}, second {s['second_correlation']:.3f} at "
                f"{s['second_offset_s']:+.3f} s, second/best pair residual {ratio}, "
                f"ambiguous {s.get('ambiguous')}"
            )


def quat(seeds: range) -> None:
    import numpy as np
    from scipy.spatial.transform import Rotation

    from axxb_cli.core.orientation import check_quat_order

    def misread(stream: PoseStream) -> PoseStream:
        q = Rotation.from_matrix(stream.poses[:, :3, :3]).as_quat()
        poses = stream.poses.copy()
        poses[:, :3, :3] = Rotation.from_quat(np.roll(q, 1, axis=1)).as_matrix()
        return stream.replace(poses=poses)

    for seed in seeds:
        data = simulate(seed)
        hand = data.hand.replace(msgtype="csv", source="hand.csv")
        for setup in SETUPS:
            eye = data.cameras[setup].detections.replace(msgtype="csv", source="eye.csv")
            given = (setup == "eye_to_hand", True)
            cases = [("right", hand, eye), ("B misread", hand, misread(eye))]
            for label, a, b in [*cases, ("A misread", misread(hand), eye)]:
                cal = calibrate(a, b, invert_a=given[0], invert_b=given[1], bootstrap=0,
                                method="kronecker")  # fmt: skip
                test = check_quat_order(cal.a, cal.b, 0.05, given, (True, True))
                read, best = test.given.translation, test.best.translation
                print(
                    f"seed {seed} {setup:11s} {label:9s} as read {read:.3f}, best other "
                    f"{best:.3f} {test.best.orders}, ratio {read / best:.2f}, "
                    f"flagged {test.mistaken}"
                )


if __name__ == "__main__":
    what, first, last = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    {"orientation": orientation, "ambiguity": ambiguity, "quat": quat}[what](range(first, last))
