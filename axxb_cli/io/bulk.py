"""Fast bulk decoding of pose messages straight from a log's index (placeholder).

``read_topic_fast`` returns None whenever it cannot handle a file, topic or layout;
the caller then falls back to the rosbags per-message path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_topic_fast(
    path: Path, topic: str, msgtype: str, time_source: str = "header"
) -> tuple[np.ndarray, np.ndarray, str | None] | None:
    """(t, poses, frame_id) for every message of ``topic``, or None to fall back."""
    return None
