"""The byte-level line split of large CSV files gives what the line-by-line split gives.

``csvfile._split_lines_plain`` (files from ``PLAIN_MIN_BYTES`` on) and
``csvfile._split_all_lines`` (every file) are run on the same files: same header, data
line numbers, kind and values per line; ``read_csv_stream`` gives bit-identical streams,
warnings and error messages whichever split runs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axxb_cli.errors import AxxbError
from axxb_cli.io import csvfile

RNG = np.random.default_rng(17)


def _rows(n: int, sep: str = ",", stamps: str = "float") -> list[str]:
    t = 1.7e9 + np.cumsum(RNG.uniform(0.001, 0.01, n))
    if stamps == "ns":
        t = (t * 1e9).astype(np.int64)
    p = RNG.normal(size=(n, 3))
    q = Rotation.random(n, random_state=RNG).as_quat()
    return [sep.join(str(v) for v in (t[i], *p[i], *q[i])) for i in range(n)]


def _variants() -> dict[str, str]:
    rows = _rows(400)
    tum = _rows(400, sep=" ")
    return {
        "header": "t,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n",
        "no header, no final newline": "\n".join(rows),
        "kind line and comments": "# axxb kind: motions\n# made by hand\n\nt,x,y,z,qx,qy,qz,qw\n"
        + "\n".join(rows)
        + "\n",
        "TUM comment header": "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(tum) + "\n",
        "TUM tabs and trailing blanks": "\n".join(r.replace(" ", " \t ", 2) + " \t" for r in tum),
        "EuRoC ns": "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],"
        "q_RS_x [],q_RS_y [],q_RS_z []\n" + "\n".join(_rows(400, stamps="ns")) + "\n",
        "BOM and non-ASCII header": "\ufefft,x,y,z,qx,qy,qz,qw,note_é\n"
        + "\n".join(r + ",é" for r in rows)
        + "\n",
        "spaces after commas": "t, x, y, z, qx, qy, qz, qw\n"
        + "\n".join(r.replace(",", ", ") for r in rows)
        + "\n",
        "a short line deep inside": "\n".join(
            [*rows[:300], rows[300].rsplit(",", 1)[0], *rows[301:]]
        ),
        "a long line deep inside": "\n".join([*rows[:250], rows[250] + ",1", *rows[251:]]),
        "a comment deep inside (line by line)": "\n".join([*rows[:200], "# pause", *rows[200:]]),
        "an indented line (line by line)": "\n".join([*rows[:100], " " + rows[100], *rows[101:]]),
        "an indented line in the head": "\n".join([*rows[:10], " " + rows[10], *rows[11:]]),
        "CR LF (line by line)": "\r\n".join(rows) + "\r\n",
        "unsorted and repeated stamps": "\n".join(
            rows[:50] + rows[40:45] + rows[60:] + rows[50:60]
        ),
    }


VARIANTS = _variants()


def _read(path: Path, plain: bool, monkeypatch: pytest.MonkeyPatch) -> object:
    monkeypatch.setattr(csvfile, "PLAIN_HEAD_LINES", 50)  # line 100 is beyond the head
    monkeypatch.setattr(csvfile, "PLAIN_MIN_BYTES", 0 if plain else 1 << 62)
    try:
        return csvfile.read_csv_stream(path)
    except AxxbError as err:
        return str(err)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_plain_split_equals_line_by_line(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    text = VARIANTS[name]
    path = tmp_path / "poses.csv"
    path.write_bytes(text.encode("utf-8"))
    raw = path.read_bytes()
    decoded = raw.decode("utf-8-sig")
    monkeypatch.setattr(csvfile, "PLAIN_MIN_BYTES", 0)
    monkeypatch.setattr(csvfile, "PLAIN_HEAD_LINES", 50)
    plain = csvfile._split_lines_plain(raw, decoded, str(path))
    full = csvfile._split_all_lines(raw, decoded, str(path))
    if "line by line" in name:
        assert plain is None
    else:
        assert plain is not None
        assert plain.header == full.header and plain.header_line == full.header_line
        assert plain.header_is_comment == full.header_is_comment
        assert plain.file_kind == full.file_kind and plain.comma == full.comma
        np.testing.assert_array_equal(plain.numbers, full.numbers)
        expected_counts = [len(csvfile._tokens(line, full.comma)) for line in full.data]
        assert plain.counts is not None
        assert plain.counts.tolist() == expected_counts
    by_bytes = _read(path, True, monkeypatch)
    by_lines = _read(path, False, monkeypatch)
    if isinstance(by_lines, str):
        assert by_bytes == by_lines
        assert "line" in by_lines
        return
    assert not isinstance(by_bytes, str), by_bytes
    assert by_bytes.t.tobytes() == by_lines.t.tobytes()  # type: ignore[attr-defined]
    assert by_bytes.poses.tobytes() == by_lines.poses.tobytes()  # type: ignore[attr-defined]
    assert by_bytes.warnings == by_lines.warnings  # type: ignore[attr-defined]
    assert by_bytes.kind == by_lines.kind  # type: ignore[attr-defined]


def test_bad_line_deep_inside_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Found by the byte counts, named as the line-by-line check names it."""
    path = tmp_path / "poses.csv"
    path.write_text(VARIANTS["a short line deep inside"])
    message = _read(path, True, monkeypatch)
    assert message == f"{path}: line 301: expected 8 comma-separated values (as on line 1), found 7"
