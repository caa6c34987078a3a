"""The log formats' file signatures: the one place that knows them.

Each entry: the full signature that identifies a readable file, a shorter prefix that
says what a file claims to be (so a damaged or unsupported-version log is named as such
rather than parsed as text), the format key of :mod:`axxb_cli.io.logs`, the usual file
extension and a description for messages.
"""

from __future__ import annotations

from typing import NamedTuple


class Signature(NamedTuple):
    magic: bytes
    prefix: bytes
    key: str
    suffix: str
    description: str


ROS1 = Signature(b"#ROSBAG V2.0", b"#ROSBAG", "ros1", ".bag", "ROS 1 bag")
MCAP = Signature(b"\x89MCAP0\r\n", b"\x89MCAP", "mcap", ".mcap", "MCAP file")
SQLITE = Signature(
    b"SQLite format 3\x00",
    b"SQLite format 3\x00",
    "ros2-sqlite3",
    ".db3",
    "ROS 2 sqlite3 bag (an SQLite database)",
)
SIGNATURES = (ROS1, MCAP, SQLITE)
#: Bytes to read from a file's start to tell its signature.
HEAD_BYTES = max(len(s.magic) for s in SIGNATURES)


def identify(head: bytes) -> Signature | None:
    """The signature whose full magic starts ``head``."""
    return next((s for s in SIGNATURES if head.startswith(s.magic)), None)


def claimed(head: bytes) -> Signature | None:
    """The signature whose prefix starts ``head`` (what the file claims to be)."""
    return next((s for s in SIGNATURES if head.startswith(s.prefix)), None)


def by_suffix(suffix: str) -> Signature | None:
    """The signature expected for a file extension such as ``".bag"``."""
    return next((s for s in SIGNATURES if s.suffix == suffix.lower()), None)
