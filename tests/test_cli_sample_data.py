"""The shipped sample data: made by its documented command, solved to the paper's accuracy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner

from axxb_cli.cli.main import cli
from axxb_cli.io.reader import read_stream

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


def test_sample_data_is_what_the_documented_command_makes(tmp_path: Path) -> None:
    script = (SAMPLE / "regenerate.sh").read_text()
    assert "axxb simulate --seed 7 --n 50 --out sample_data" in script
    result = CliRunner().invoke(
        cli, ["simulate", "--seed", "7", "--n", "50", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.stderr
    for name in ("A.csv", "B.csv"):
        shipped, fresh = read_stream(SAMPLE / name), read_stream(tmp_path / name)
        assert shipped.kind == fresh.kind == "motions"
        np.testing.assert_array_equal(shipped.t, fresh.t)
        np.testing.assert_allclose(shipped.poses, fresh.poses, rtol=0, atol=1e-14)
    shipped_truth = yaml.safe_load((SAMPLE / "truth.yaml").read_text())
    fresh_truth = yaml.safe_load((tmp_path / "truth.yaml").read_text())
    assert shipped_truth["parameters"] == fresh_truth["parameters"]
    np.testing.assert_allclose(shipped_truth["X"], fresh_truth["X"], rtol=0, atol=1e-15)


def test_quick_start_command_meets_the_papers_accuracy() -> None:
    args = [
        "solve",
        str(SAMPLE / "A.csv"),
        str(SAMPLE / "B.csv"),
        "--truth",
        str(SAMPLE / "truth.yaml"),
    ]
    result = CliRunner().invoke(cli, [*args, "--format", "json"])
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["errors"]["rotation_rad"] <= 1e-12
    assert data["errors"]["translation_rel"] <= 1e-12
    assert data["n_a"] == data["n_b"] == 50
