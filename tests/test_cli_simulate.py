"""`axxb simulate`: files, truth, determinism, scrambling, and every log format -> solve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from axxb_cli.cli.main import cli
from axxb_cli.core import se3
from axxb_cli.io.reader import read_stream


def invoke(*args: object) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.stderr, result.exception)
    return result.stdout


def test_csv_files_say_they_hold_motions(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "1", "--n", "12", "--out", tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["A.csv", "B.csv", "truth.yaml"]
    for name in ("A.csv", "B.csv"):
        lines = (tmp_path / name).read_text().splitlines()
        assert lines[0] == "# axxb kind: motions"
        assert lines[1] == "t,x,y,z,qx,qy,qz,qw"
        assert len(lines) == 2 + 12
        assert [float(line.split(",")[0]) for line in lines[2:]] == list(range(1, 13))
        assert read_stream(tmp_path / name).kind == "motions"
    truth = yaml.safe_load((tmp_path / "truth.yaml").read_text())
    assert truth["parameters"] == {
        "generator": "eq44",
        "n": 12,
        "sigma": 0.9,
        "scramble": 0.3,
        "noise_rot": 0.0,
        "noise_trans": 0.0,
        "seed": 1,
    }
    X = np.array(truth["X"])
    np.testing.assert_allclose(se3.exp(np.array(truth["x_twist"])), X, atol=1e-14)
    # The default X is exp of a random *unit* twist.
    assert np.linalg.norm(truth["x_twist"]) == pytest.approx(1.0, abs=1e-12)


def test_same_seed_same_bytes_other_seed_other_data(tmp_path: Path) -> None:
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        invoke("simulate", "--seed", seed, "--out", tmp_path / name)
    for file in ("A.csv", "B.csv", "truth.yaml"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes()
    assert (tmp_path / "a" / "A.csv").read_bytes() != (tmp_path / "c" / "A.csv").read_bytes()


def test_unseeded_run_records_its_seed_and_reproduces(tmp_path: Path) -> None:
    invoke("simulate", "--out", tmp_path / "free")
    seed = yaml.safe_load((tmp_path / "free" / "truth.yaml").read_text())["parameters"]["seed"]
    invoke("simulate", "--seed", seed, "--out", tmp_path / "again")
    assert (tmp_path / "free" / "B.csv").read_bytes() == (tmp_path / "again" / "B.csv").read_bytes()


@pytest.mark.parametrize("rate", [0.0, 0.3, 1.0])
def test_scramble_moves_exactly_that_fraction(tmp_path: Path, rate: float) -> None:
    invoke("simulate", "--seed", "2", "--n", "40", "--scramble", rate, "--out", tmp_path)
    A = read_stream(tmp_path / "A.csv").poses
    B = read_stream(tmp_path / "B.csv").poses
    X = np.array(yaml.safe_load((tmp_path / "truth.yaml").read_text())["X"])
    partner = se3.inverse(X) @ A @ X  # the B_i of Eq. (46)
    lost = np.abs(B - partner).max(axis=(1, 2)) > 1e-9
    assert lost.sum() == round(rate * 40)


def test_given_x_and_b0_twists_and_files(tmp_path: Path) -> None:
    twist = [0.1, -0.2, 0.3, 0.5, -0.4, 0.2]
    invoke(
        "simulate",
        "--seed",
        "3",
        "--x",
        ",".join(map(str, twist)),
        "--b0",
        "0,0,1,0,0,0",
        "--out",
        tmp_path / "t",
    )
    truth = yaml.safe_load((tmp_path / "t" / "truth.yaml").read_text())
    np.testing.assert_allclose(truth["X"], se3.exp(np.array(twist)), atol=1e-15)
    np.testing.assert_allclose(truth["B0"], se3.exp(np.array([0, 0, 1.0, 0, 0, 0])), atol=1e-15)
    # The truth file itself is accepted as --x.
    invoke("simulate", "--seed", "4", "--x", tmp_path / "t" / "truth.yaml", "--out", tmp_path / "f")
    again = yaml.safe_load((tmp_path / "f" / "truth.yaml").read_text())
    assert again["X"] == truth["X"]


def test_noise_is_applied(tmp_path: Path) -> None:
    invoke(
        "simulate", "--seed", "9", "--noise-rot", "0.01", "--noise-trans", "0.01", "--out", tmp_path
    )
    data = json.loads(
        invoke(
            "solve",
            tmp_path / "A.csv",
            tmp_path / "B.csv",
            "--truth",
            tmp_path / "truth.yaml",
            "--format",
            "json",
        )
    )
    assert 1e-6 < data["errors"]["rotation_rad"] < 0.1
    assert 1e-6 < data["errors"]["translation_rel"] < 0.5


def test_eq45_round_trip_is_exact(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "11", "--generator", "eq45", "--scramble", "1", "--out", tmp_path)
    data = json.loads(
        invoke(
            "solve",
            tmp_path / "A.csv",
            tmp_path / "B.csv",
            "--truth",
            tmp_path / "truth.yaml",
            "--format",
            "json",
        )
    )
    assert data["errors"]["rotation_rad"] <= 1e-12
    assert data["errors"]["translation_rel"] <= 1e-12


@pytest.mark.parametrize("fmt", ["bag", "ros2", "ros2-mcap", "mcap"])
def test_log_formats_solve_to_the_papers_accuracy(tmp_path: Path, fmt: str) -> None:
    invoke("simulate", "--seed", "5", "--n", "30", "--format", fmt, "--out", tmp_path)
    truth = yaml.safe_load((tmp_path / "truth.yaml").read_text())
    log = tmp_path / truth["files"]["log"]
    assert log.exists()
    hand = read_stream(log, topic="/hand/pose")
    assert len(hand) == 31
    np.testing.assert_array_equal(hand.poses[0], np.eye(4))  # P_0 = I at t = 0
    np.testing.assert_array_equal(hand.t, np.arange(31.0))
    common = [
        "--a-topic",
        "/hand/pose",
        "--b-topic",
        "/eye/pose",
        "--truth",
        tmp_path / "truth.yaml",
        "--format",
        "json",
        "--method",  # the paper's accuracy is batch's (auto pairs logs by their stamps)
        "batch",
    ]
    batch = json.loads(invoke("solve", log, log, *common))
    assert batch["motions"]["construction"] == "uniform"
    # independent draws, not a trajectory: the default clock sync and outlier rejection
    # step aside (offset 0, nothing rejected) and no bootstrap runs by default
    assert batch["sync"]["applied"] is False and batch["sync"]["total_offset_s"] == 0.0
    assert "not a sampled trajectory" in batch["sync"]["note"]
    assert batch["robust"]["a"]["rejected"] == batch["robust"]["b"]["rejected"] == 0
    assert "uncertainty" not in batch
    assert batch["n_a"] == batch["n_b"] == 30  # the identity at the reference is dropped
    assert batch["errors"]["rotation_rad"] <= 1e-12
    assert batch["errors"]["translation_rel"] <= 1e-12
    assert batch["frames"]["a_reference"] == "base"
    # The log motions equal the CSV motions of the same seed.
    invoke("simulate", "--seed", "5", "--n", "30", "--out", tmp_path / "csv")
    csv = json.loads(
        invoke("solve", tmp_path / "csv" / "A.csv", tmp_path / "csv" / "B.csv", "--format", "json")
    )
    np.testing.assert_allclose(batch["X"], csv["X"], atol=1e-12)
    # kronecker pairs by time: 31 pairs, but 30 % of B lost their partner.
    kron = json.loads(invoke("solve", log, log, *common, "-m", "kronecker"))
    assert kron["motions"]["pairs"] == 31
    assert kron["motions"]["pairs_dropped"] == 0
    assert kron["errors"]["rotation_rad"] > 1e-3
