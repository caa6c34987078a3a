"""`axxb compare`: the paper's experiment (table, raw results, plot) and files side by side."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from axxb_cli.cli.main import cli
from axxb_cli.cli.tables import sci, summarize_experiment

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
METHODS = ["batch", "batch1", "batch2", "kronecker"]


def invoke(*args: object) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.stderr, result.exception)
    return result.stdout


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, list[dict], Path]:
    out = tmp_path_factory.mktemp("compare")
    table = invoke(
        "compare", "--trials", "4", "--rates", "0,0.5,1", "--seed", "3",
        "--out", out / "raw.csv", "--plot", out / "fig.png",
    )  # fmt: skip
    with (out / "raw.csv").open() as handle:
        records = list(csv.DictReader(handle))
    for r in records:
        r["rate"] = float(r["rate"])
        r["rotation_error"] = float(r["rotation_error"])
        r["translation_error"] = float(r["translation_error"])
    return table, records, out


def test_raw_records_cover_every_combination(experiment) -> None:
    _, records, _ = experiment
    assert len(records) == 2 * 3 * 4 * 4
    keys = {(r["generator"], r["rate"], r["trial"], r["method"]) for r in records}
    assert len(keys) == len(records)
    assert {r["method"] for r in records} == set(METHODS)


def test_reproduces_the_papers_qualitative_result(experiment) -> None:
    _, records, _ = experiment

    def errors(method: str, rate: float | None = None, key: str = "rotation_error") -> np.ndarray:
        return np.array(
            [
                r[key]
                for r in records
                if r["method"] == method and (rate is None or r["rate"] == rate)
            ]
        )

    for method in ("batch", "batch1", "batch2"):  # flat across rates, exact rotations
        assert errors(method).max() < 1e-10
    assert errors("batch", key="translation_error").max() < 1e-10
    assert errors("kronecker", 0.0).max() < 1e-10  # exact with full correspondence
    for rate in (0.5, 1.0):
        assert errors("kronecker", rate).mean() > 1e-2


def test_table_shows_mean_and_median_of_the_raw_records(experiment) -> None:
    table, records, _ = experiment
    for generator in ("eq44", "eq45"):
        assert f"{generator}: rotation error (rad), Eq. (47), mean / median over 4 trials" in table
        assert f"{generator}: relative translation error, Eq. (48)" in table
    summary = summarize_experiment(records)
    kron = [
        s
        for s in summary
        if s["method"] == "kronecker" and s["rate"] == 1.0 and s["generator"] == "eq45"
    ]
    values = [
        r["rotation_error"]
        for r in records
        if r["method"] == "kronecker" and r["rate"] == 1.0 and r["generator"] == "eq45"
    ]
    assert kron[0]["rotation_mean"] == pytest.approx(np.mean(values))
    assert f"{sci(np.mean(values))} / {sci(np.median(values))}" in table
    assert all(rate in table for rate in ("0%", "50%", "100%"))


def test_plot_is_a_real_png(experiment) -> None:
    _, _, out = experiment
    data = (out / "fig.png").read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert len(data) > 10_000


def test_json_output_and_determinism(tmp_path: Path) -> None:
    args = [
        "compare",
        "--trials",
        "2",
        "--rates",
        "0.5",
        "--methods",
        "batch,kronecker",
        "--generators",
        "eq45",
    ]
    first = invoke(*args, "--out", tmp_path / "a.json")
    second = invoke(*args, "--out", tmp_path / "b.json")
    assert first == second
    a = json.loads((tmp_path / "a.json").read_text())
    assert a == json.loads((tmp_path / "b.json").read_text())
    assert a["parameters"]["methods"] == ["batch", "kronecker"]
    assert len(a["records"]) == 2 * 2
    assert {s["method"] for s in a["summary"]} == {"batch", "kronecker"}
    other_seed = invoke(*args, "--seed", "1")
    assert other_seed != first


def test_compare_rejects_bad_options(tmp_path: Path) -> None:
    runner = CliRunner()
    for args in (
        ["compare", "--methods", "batch,nope"],
        ["compare", "--rates", "0,2"],
        ["compare", "--out", str(tmp_path / "raw.txt")],
        ["compare", "only_one_file.csv"],
        ["compare", "--a-topic", "/x"],
    ):
        result = runner.invoke(cli, args)
        assert result.exit_code == 2, (args, result.stderr)
        assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_compare_files_side_by_side(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "7", "--out", tmp_path)
    a, b, truth = tmp_path / "A.csv", tmp_path / "B.csv", tmp_path / "truth.yaml"
    text = invoke(
        "compare", a, b, "--truth", truth, "-o", tmp_path / "all.json",
        "--methods", ",".join(METHODS),
    )  # fmt: skip
    for method in METHODS:
        assert f"X ({method}):" in text
    assert "pairwise differences" in text
    data = json.loads((tmp_path / "all.json").read_text())
    assert list(data["methods"]) == METHODS
    assert data["methods"]["batch"]["errors"]["rotation_rad"] <= 1e-12
    pairs = {tuple(d["methods"]): d for d in data["differences"]}
    assert len(pairs) == 6
    # The three batch methods are exact in rotation on the paper's data (Figs. 4, 7) but
    # differ in translation; kronecker on scrambled data is degrees away.
    assert pairs[("batch", "batch1")]["rotation_deg"] < 1e-10
    assert pairs[("batch", "batch1")]["translation"] > 1e-3
    assert pairs[("batch", "kronecker")]["rotation_deg"] > 0.1
    solo = json.loads(invoke("solve", a, b, "-m", "batch2", "--format", "json"))
    assert data["methods"]["batch2"]["X"] == solo["X"]


def test_plot_without_matplotlib_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    result = CliRunner().invoke(
        cli,
        ["compare", "--trials", "1", "--rates", "0", "--out", str(tmp_path / "raw.csv"),
         "--plot", str(tmp_path / "fig.png")],
    )  # fmt: skip
    assert result.exit_code == 1
    assert "needs matplotlib" in result.stderr
    assert "pip install" in result.stderr
    assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []  # no raw results either: nothing half-done
