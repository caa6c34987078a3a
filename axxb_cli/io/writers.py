"""Results as YAML / JSON, pose streams as CSV, and the atomic file write behind them all.

* :func:`dump` renders an output document (:mod:`axxb_cli.io.report` builds them) as
  YAML (PyYAML, block style, every float at full ``repr`` precision) or JSON.
* :func:`write_atomic` writes bytes or text to a temporary file in the destination's
  directory, fsyncs it and renames it over the destination with :func:`os.replace`: a
  failing or interrupted run never leaves a partial file, and an existing file is either
  replaced whole or left byte-identical.
* :func:`write_stream_csv` writes a :class:`~axxb_cli.core.stream.PoseStream` as
  ``t,x,y,z,qx,qy,qz,qw`` rows (seconds, Hamilton quaternion scalar last, ``%.17g``), which
  :mod:`axxb_cli.io.csvfile` reads back bit for bit up to the quaternion round trip.
* :func:`read_truth` reads a ground-truth X (``X:`` as a 4x4 list) from YAML or JSON.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError
from axxb_cli.io.report import plain

#: Output formats and the file extensions that select them.
RESULT_FORMATS: dict[str, tuple[str, ...]] = {"yaml": (".yaml", ".yml"), "json": (".json",)}

#: The first line of a CSV written for a given stream kind; csvfile.py recognises it.
KIND_LINE = "# axxb kind: {kind}"

CSV_HEADER = "t,x,y,z,qx,qy,qz,qw"


# --------------------------------------------------------------------------- YAML / JSON


class _Dumper(yaml.SafeDumper):
    """Block-style YAML; lists of numbers (matrix rows, vectors) on one line each."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = bool(data) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def to_yaml(data: Any) -> str:
    """YAML text: keys in insertion order, floats at full repr precision (PyYAML)."""
    return yaml.dump(
        plain(data),
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=1 << 16,
    )


def to_json(data: Any) -> str:
    """JSON text, indented, floats at full repr precision."""
    return json.dumps(plain(data), indent=2, allow_nan=False) + "\n"


def dump(data: Any, fmt: str) -> str:
    """Render ``data`` as ``"yaml"`` or ``"json"``."""
    if fmt == "yaml":
        return to_yaml(data)
    if fmt == "json":
        return to_json(data)
    raise AxxbError(f"unknown output format {fmt!r}; choose yaml or json")


def format_from_path(path: str | os.PathLike[str]) -> str | None:
    """``"yaml"`` / ``"json"`` from the file extension, None when it says neither."""
    suffix = Path(path).suffix.lower()
    for fmt, suffixes in RESULT_FORMATS.items():
        if suffix in suffixes:
            return fmt
    return None


# --------------------------------------------------------------------------- atomic write


def _target_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _os_error_message(path: Path, err: OSError) -> str:
    if err.errno == errno.ENOSPC:
        return f"{path}: the disk is full (no space left on device); free some space and rerun"
    if err.errno == errno.EDQUOT:
        return f"{path}: disk quota exceeded; free some space and rerun"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"{path}: permission denied; choose a writable output path"
    if err.errno == errno.ENOENT:
        return f"{path}: cannot create a file in {path.parent}; choose another output path"
    return f"{path}: cannot write: {err.strerror or err}"


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` to ``path`` all-or-nothing.

    The bytes go to a temporary file in the same directory, are flushed and fsynced,
    and the file is renamed over ``path`` (:func:`os.replace`, atomic on POSIX). On any
    failure (including KeyboardInterrupt) the temporary file is removed and ``path`` is
    left as it was. An existing file's permission bits are kept.

    Raises:
        AxxbError: the directory does not exist, ``path`` is a directory, permission is
            denied, the disk is full, or any other OS error (one line naming ``path``).
    """
    dest = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    parent = dest.parent
    if dest.is_dir():
        raise AxxbError(f"{dest}: is a directory; give a file name to write to")
    if not parent.exists():
        raise AxxbError(f"{dest}: directory {parent} does not exist; create it first")
    if not parent.is_dir():
        raise AxxbError(f"{dest}: {parent} is not a directory")
    mode = _target_mode(dest)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=parent)
    except OSError as err:
        raise AxxbError(_os_error_message(dest, err)) from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, dest)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise AxxbError(_os_error_message(dest, err)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(parent)
    return dest


def _fsync_directory(directory: Path) -> None:
    """Make the rename durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- pose CSV


def stream_csv_text(stream: PoseStream, kind_line: bool | None = None) -> str:
    """The CSV text of a stream: ``t,x,y,z,qx,qy,qz,qw`` rows at ``%.17g`` precision.

    ``kind_line``: write ``# axxb kind: <stream.kind>`` as the first line; by default
    only for motion streams (a pose CSV then starts with its header, as other tools
    expect; the reader's default kind is poses).
    """
    poses = np.asarray(stream.poses, dtype=np.float64)
    t = np.asarray(stream.t, dtype=np.float64)
    if not (np.isfinite(poses).all() and np.isfinite(t).all()):
        raise AxxbError(f"{stream.name or 'stream'}: contains NaN or infinite values")
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat() if len(t) else np.zeros((0, 4))
    table = np.column_stack([t, poses[:, :3, 3], quats]) if len(t) else np.zeros((0, 8))
    if kind_line is None:
        kind_line = stream.kind == "motions"
    lines = [KIND_LINE.format(kind=stream.kind)] if kind_line else []
    lines.append(CSV_HEADER)
    lines.extend(",".join(f"{v:.17g}" for v in row) for row in table)
    return "\n".join(lines) + "\n"


def write_stream_csv(
    path: str | os.PathLike[str], stream: PoseStream, kind_line: bool | None = None
) -> Path:
    """Write ``stream`` atomically as CSV (see :func:`stream_csv_text`)."""
    return write_atomic(path, stream_csv_text(stream, kind_line))


# --------------------------------------------------------------------------- truth


def read_truth(path: str | os.PathLike[str]) -> np.ndarray:
    """The ground-truth X (4, 4) from a YAML or JSON file with key ``X`` (a 4x4 list).

    Files written by ``axxb simulate`` (truth.yaml) and by ``axxb solve`` qualify.

    Raises:
        AxxbError: missing / unreadable file, no ``X`` key, or X not a rigid 4x4.
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AxxbError(
            f"{source}: no such file; give the truth file written by simulate"
        ) from None
    except IsADirectoryError:
        raise AxxbError(f"{source}: is a directory; give a YAML or JSON file with key X") from None
    except (OSError, UnicodeDecodeError) as err:
        raise AxxbError(f"{source}: cannot read the truth file: {err}") from None
    try:
        data = yaml.safe_load(text)  # JSON is YAML
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise AxxbError(f"{source}: not valid YAML or JSON{where}") from None
    if not isinstance(data, dict) or "X" not in data:
        raise AxxbError(f"{source}: no key 'X'; the truth file needs X as a 4x4 list")
    try:
        X = np.array(data["X"], dtype=np.float64)
    except (TypeError, ValueError):
        raise AxxbError(f"{source}: X is not a 4x4 list of numbers") from None
    if X.shape != (4, 4) or not np.isfinite(X).all():
        raise AxxbError(f"{source}: X must be a 4x4 list of finite numbers, got shape {X.shape}")
    R = X[:3, :3]
    if (
        np.abs(R.T @ R - np.eye(3)).max() > 1e-6
        or np.linalg.det(R) <= 0
        or np.abs(X[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9
    ):
        raise AxxbError(f"{source}: X is not a rigid transform (rotation block not orthonormal)")
    return X
