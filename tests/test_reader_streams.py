"""read_streams: several streams from one file in one pass, equal to read_stream each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from logfixtures import log_name, tf_tree_log

from axxb_cli.errors import AxxbError
from axxb_cli.io import bulk
from axxb_cli.io.reader import StreamRequest, read_stream, read_streams

REQUESTS = [
    {"frames": "world:tool"},
    {"topic": "/pose"},
    {"frames": "tool:base", "time_source": "header"},
    {"frames": "world:link", "time_source": "log"},
    {"frames": "world:tool"},
]


@pytest.mark.parametrize("fmt", ["bag", "ros2", "ros2-mcap", "mcap"])
def test_read_streams_equals_read_stream(
    tmp_path: Path, fmt: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tf_tree_log(tmp_path / log_name(fmt), fmt) and tmp_path / log_name(fmt)
    singles = [read_stream(path, **r) for r in REQUESTS]
    calls: list[tuple[str, ...]] = []
    original = bulk.read_tf_bulk

    def counting(p, topics, time_source="header", values=True):
        calls.append((*sorted(topics), time_source))
        return original(p, topics, time_source, values)

    monkeypatch.setattr(bulk, "read_tf_bulk", counting)
    many = read_streams(path, [*REQUESTS[:2], StreamRequest(**REQUESTS[2]), *REQUESTS[3:]])
    # one TF decode per time source, whatever the number of chains
    assert sorted(calls) == [("/tf", "/tf_static", "header"), ("/tf", "/tf_static", "log")]
    assert len(many) == len(singles)
    for got, want in zip(many, singles, strict=True):
        np.testing.assert_array_equal(got.t, want.t)
        np.testing.assert_array_equal(got.poses, want.poses)
        assert (got.frames, got.topic, got.warnings) == (want.frames, want.topic, want.warnings)
    assert len(many[0]) > 50 and not np.array_equal(many[0].poses[:5], many[3].poses[:5])


def test_read_streams_csv_and_errors(tmp_path: Path) -> None:
    sample = Path(__file__).resolve().parent.parent / "sample_data" / "A.csv"
    a, b = read_streams(sample, [{}, {"kind": "motions"}])
    want = read_stream(sample)
    np.testing.assert_array_equal(a.poses, want.poses)
    assert b.kind == "motions"
    with pytest.raises(AxxbError, match=r"unknown time source"):
        read_streams(sample, [{"time_source": "wall"}])
    path = tmp_path / log_name("mcap")
    tf_tree_log(path, "mcap")
    with pytest.raises(AxxbError, match=r"TF frame 'nowhere' does not exist"):
        read_streams(path, [{"topic": "/pose"}, {"frames": "world:nowhere"}])
