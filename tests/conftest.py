"""Session fixtures shared by the test modules.

``realistic_logs``: the realistic recording of :mod:`recordings` (UR arm on /tf, an
eye-in-hand and an eye-to-hand detector camera), written once per session as a ROS 1
bag and a ROS 2 MCAP: ``realistic_logs[fmt][setup]`` is a :class:`recordings.Recording`.
``realistic_streams``: the same logs read back once: ``realistic_streams[fmt]`` is
``{"hand": PoseStream, "eye_in_hand": PoseStream, "eye_to_hand": PoseStream}``.
"""

from __future__ import annotations

from typing import Any

import pytest
from recordings import FORMATS, HAND_FRAMES, SETUPS, realistic_recording_log


@pytest.fixture(scope="session")
def realistic_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    directory = tmp_path_factory.mktemp("realistic")
    names = {"bag": "run.bag", "mcap": "run.mcap"}
    return {fmt: realistic_recording_log(directory / names[fmt], fmt) for fmt in FORMATS}


@pytest.fixture(scope="session")
def realistic_streams(realistic_logs: dict[str, Any]) -> dict[str, Any]:
    from axxb_cli.io.reader import read_stream

    out: dict[str, Any] = {}
    for fmt, recordings in realistic_logs.items():
        path = recordings["eye_in_hand"].path
        out[fmt] = {"hand": read_stream(path, frames=HAND_FRAMES)}
        for setup in SETUPS:
            out[fmt][setup] = read_stream(path, topic=recordings[setup].topic)
    return out
