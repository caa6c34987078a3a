"""One recording given as A and B under two names is refused, naming both files."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from reliability_common import run_cli

from axxb_cli import UsageError, calibrate, read_stream

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


def test_a_copied_file_is_refused(tmp_path: Path) -> None:
    copy = tmp_path / "B_copy.csv"
    shutil.copyfile(SAMPLE / "A.csv", copy)
    a, b = read_stream(SAMPLE / "A.csv"), read_stream(copy)
    with pytest.raises(UsageError, match=r"hold the same \d+ poses at the same stamps"):
        calibrate(a, b, bootstrap=0)
    result = run_cli("solve", SAMPLE / "A.csv", copy)
    assert result.exit_code == 1
    assert "A.csv" in result.stderr and "B_copy.csv" in result.stderr
    assert "Traceback" not in result.stderr


def test_one_changed_pose_is_not_the_same_content(tmp_path: Path) -> None:
    a = read_stream(SAMPLE / "A.csv")
    poses = a.poses.copy()
    poses[3, 0, 3] += 1e-9
    b = type(a)(t=a.t.copy(), poses=poses, source=str(tmp_path / "other.csv"))
    from axxb_cli.checks import same_content

    assert not same_content(a, b)
    assert same_content(a, type(a)(t=a.t.copy(), poses=a.poses.copy(), source="x.csv"))
