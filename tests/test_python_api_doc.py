"""docs/python-api.md runs as written, and the library call is the CLI's pipeline.

* The page's ``python`` code blocks are executed in order, in one namespace, from the
  repository root (they read the shared recordings at ``../shared/data/eth-hand-eye``).
* ``calibrate(read_stream(hand), read_stream(eye))`` equals ``axxb solve hand eye
  --format json`` on both shared recordings: X to 1e-12, the same warnings, the same
  document.
* The public names and the error kinds.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import axxb_cli
from axxb_cli.cli.main import cli
from axxb_cli.core import se3

REPO = Path(__file__).resolve().parents[1]
ETH_DIR = REPO.parent / "shared" / "data" / "eth-hand-eye"
needs_shared = pytest.mark.skipif(not ETH_DIR.is_dir(), reason="shared recordings not present")

RECORDINGS = {
    "primesense": (
        "2017-04-09-18-14-38_vicon_prime_sense.csv",
        "2017-04-09-18-14-38_W_camera_rgb_image_raw.csv",
    ),
    "falcon_d": (
        "5_falcon_merged_vicon_falcon-2017-04-07-12-36-38.csv",
        "5_falcon_merged-2017-04-07-12-36-38_W_d.csv",
    ),
}


def code_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.DOTALL)


@needs_shared
def test_python_api_page_runs(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.chdir(REPO)
    blocks = code_blocks(REPO / "docs" / "python-api.md")
    assert len(blocks) >= 5
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "docs/python-api.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "Calibration(method=" in out
    assert "unknown method 'nonsense'" in out
    assert "falcon d: t =" in out


@needs_shared
@pytest.mark.parametrize("name", sorted(RECORDINGS))
def test_calibrate_equals_the_cli_document(name: str) -> None:
    hand, eye = (str(ETH_DIR / f) for f in RECORDINGS[name])
    result = CliRunner().invoke(cli, ["solve", hand, eye, "--format", "json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    calibration = axxb_cli.calibrate(axxb_cli.read_stream(hand), axxb_cli.read_stream(eye))
    assert np.abs(calibration.X - np.array(document["X"])).max() <= 1e-12
    assert calibration.warnings == document["warnings"]
    assert json.loads(json.dumps(calibration.to_dict())) == document


def test_public_names() -> None:
    names = dir(axxb_cli)
    for hidden in ("Any", "TYPE_CHECKING", "annotations", "typing", "importlib"):
        assert hidden not in names
    for public in (
        "calibrate",
        "Calibration",
        "CalibrationOptions",
        "compare_recordings",
        "read_stream",
        "solve",
        "SOLVERS",
        "AxxbError",
        "ReadError",
        "DegenerateMotionError",
        "SyncError",
        "UsageError",
    ):
        assert public in names
        assert getattr(axxb_cli, public) is not None


def test_error_kinds(tmp_path: Path) -> None:
    with pytest.raises(axxb_cli.ReadError) as missing:
        axxb_cli.read_stream(tmp_path / "missing.csv")
    assert isinstance(missing.value, axxb_cli.AxxbError)
    assert missing.value.source == str(tmp_path / "missing.csv")
    # single-axis motions cannot determine X: refused by every batch method
    rng = np.random.default_rng(1)
    xi = np.zeros((40, 6))
    xi[:, 2] = rng.uniform(0.2, 1.5, 40)
    xi[:, 3:] = rng.normal(0.0, 0.3, (40, 3))
    A = se3.exp(xi)
    X = se3.exp(np.array([0.3, -0.2, 0.5, 0.1, 0.2, 0.3]))
    B = se3.inverse(X) @ A @ X
    for method in ("batch", "batch1", "batch2", "kronecker"):
        with pytest.raises(axxb_cli.DegenerateMotionError):
            axxb_cli.calibrate(A, B, method=method)
    with pytest.raises(axxb_cli.UsageError, match="unknown option"):
        axxb_cli.calibrate(A, B, metod="batch")


def test_pose_streams_given_to_solve_are_refused() -> None:
    stream = axxb_cli.PoseStream(np.arange(5.0), np.broadcast_to(np.eye(4), (5, 4, 4)))
    with pytest.raises(axxb_cli.UsageError, match="calibrate"):
        axxb_cli.solve(stream, stream)


def test_absolute_poses_as_motions_are_warned() -> None:
    """Absolute poses of hand and eye are not conjugate: their angles differ."""
    rng = np.random.default_rng(4)
    X = se3.exp(np.array([0.3, -0.2, 0.5, 0.1, 0.2, 0.3]))
    Y = se3.exp(np.array([1.0, 1.5, -0.5, 0.8, 0.2, 0.1]))
    P = se3.exp(np.concatenate([rng.normal(0, 0.4, (60, 3)), rng.normal(0, 0.2, (60, 3))], 1))
    Q = se3.inverse(Y) @ P @ X  # P X = Y Q
    motions = axxb_cli.solve(se3.inverse(P[:1]) @ P[1:], se3.inverse(Q[:1]) @ Q[1:])
    assert not any("rotation angles" in w for w in motions.warnings)
    poses = axxb_cli.solve(P, Q)
    assert any("rotation angles of the A and B motions differ" in w for w in poses.warnings)


def test_calibration_options_are_the_cli_defaults() -> None:
    """--help's defaults come from CalibrationOptions (one source)."""
    from axxb_cli.cli.solve_cmd import solve

    defaults = {p.name: p.default for p in solve.params}
    options = axxb_cli.CalibrationOptions()
    for name in ("fit", "motions", "time_offset", "seed"):
        assert defaults[name] == getattr(options, name), name
