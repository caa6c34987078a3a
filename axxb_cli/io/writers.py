"""Results as YAML / JSON, pose streams as CSV, and the atomic file write behind them all.

* :func:`dump` renders an output document (:mod:`axxb_cli.io.report` builds them) as
  YAML (PyYAML, block style, every float at full ``repr`` precision) or JSON.
* :func:`write_atomic` writes bytes or text to a temporary file in the destination's
  directory, fsyncs it and renames it over the destination with :func:`os.replace`: a
  failing or interrupted run never leaves a partial file, and an existing file is either
  replaced whole or left byte-identical. Only regular files and missing paths are
  replaced (:func:`resolve_output`): a character device, a FIFO or ``/dev/stdout`` is
  written through, a symbolic link is followed to its target, a directory, block device
  or socket is refused; a 255-byte name works (the temporary name is shortened).
* :func:`check_output_not_input` refuses an output path that is an input of the same
  run (same device and inode, or inside an input bag directory); commands call it with
  their inputs before reading anything.
* :func:`write_stream_csv` writes a :class:`~axxb_cli.core.stream.PoseStream` as
  ``t,x,y,z,qx,qy,qz,qw`` rows (seconds, Hamilton quaternion scalar last, ``%.17g``), which
  :mod:`axxb_cli.io.csvfile` reads back bit for bit up to the quaternion round trip.
* :func:`read_truth` reads a ground-truth X (``X:`` as a 4x4 list) from YAML or JSON.
"""

from __future__ import annotations

import errno
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError
from axxb_cli.io import stdstreams
from axxb_cli.io.floattext import format_rows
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

#: Paths that name one of this process's open file descriptors (``/dev/stdout`` is a link
#: to ``/proc/self/fd/1``): the output is written to that descriptor, never renamed over.
_FD_PATHS = re.compile(r"^/(?:dev/fd|proc/(?:self|thread-self|\d+)/fd)/(\d+)$")
_STD_NAMES = {"/dev/stdin": 0, "/dev/stdout": 1, "/dev/stderr": 2}
#: File-name length when the file system does not say (NAME_MAX on Linux and macOS).
DEFAULT_NAME_MAX = 255
_TEMP_SUFFIX = ".tmp"
_TEMP_RANDOM = 8  # characters of tempfile's random part
_FD_NAMES = stdstreams.NAMES


def _name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return DEFAULT_NAME_MAX


def _fd_of(path: str) -> int | None:
    """The descriptor a ``/dev/stdout``-like path names, else None."""
    if path in _STD_NAMES:
        return _STD_NAMES[path]
    match = _FD_PATHS.match(path)
    if match is None:
        return None
    if match.group(0).startswith("/proc/") and "/self/" not in path and "/thread-self/" not in path:
        pid = int(path.split("/")[2])
        if pid != os.getpid():
            return None
    return int(match.group(1))


@dataclass(frozen=True)
class OutputTarget:
    """Where :func:`write_atomic` puts the bytes for a given ``-o`` path.

    ``kind``: ``"file"`` (a regular file or a missing path: written atomically at
    ``path``, the symbolic links of the given path followed), ``"through"`` (a character
    device or a FIFO: opened and written, never replaced) or ``"fd"`` (``/dev/stdout``,
    ``/dev/fd/N``: written to descriptor ``fd``).
    """

    kind: str
    path: Path
    fd: int | None = None


def resolve_output(path: str | os.PathLike[str]) -> OutputTarget:
    """How ``path`` is to be written (see :class:`OutputTarget`); nothing is created.

    Symbolic links are followed to their final target (also a dangling link: the file is
    created where it points). A directory, a block device or a socket is refused.

    Raises:
        AxxbError: the path is a directory, a block device or a socket, a link loop, or a
            file name longer than the file system allows.
    """
    given = Path(path)
    current = os.path.abspath(os.fspath(given))
    for _ in range(64):
        fd = _fd_of(current)
        if fd is not None:
            return OutputTarget("fd", Path(current), fd)
        directory, name = os.path.split(current)
        try:
            directory = os.path.realpath(directory)
        except OSError as err:  # pragma: no cover - realpath rarely fails
            raise AxxbError(_os_error_message(given, err)) from None
        current = os.path.join(directory, name)
        if name and len(os.fsencode(name)) > _name_max(Path(directory)):
            raise AxxbError(
                f"{given}: the file name is {len(os.fsencode(name))} bytes long; the file "
                f"system allows at most {_name_max(Path(directory))}: choose a shorter name"
            )
        try:
            info = os.lstat(current)
        except FileNotFoundError:
            return OutputTarget("file", Path(current))
        except NotADirectoryError:
            raise AxxbError(f"{given}: {Path(directory)} is not a directory") from None
        except OSError as err:
            raise AxxbError(_os_error_message(given, err)) from None
        if stat.S_ISLNK(info.st_mode):
            try:
                target = os.readlink(current)
            except OSError as err:
                raise AxxbError(_os_error_message(given, err)) from None
            current = os.path.normpath(os.path.join(directory, target))
            continue
        if stat.S_ISREG(info.st_mode):
            return OutputTarget("file", Path(current))
        if stat.S_ISDIR(info.st_mode):
            raise AxxbError(f"{given}: is a directory; give a file name to write to")
        if stat.S_ISCHR(info.st_mode) or stat.S_ISFIFO(info.st_mode):
            return OutputTarget("through", Path(current))
        what = "a block device (a disk)" if stat.S_ISBLK(info.st_mode) else "a socket"
        raise AxxbError(
            f"{given}: is {what}; refusing to write the output onto it: give a file name"
        )
    raise AxxbError(f"{given}: too many levels of symbolic links; check the path")


def _input_identity(path: str | os.PathLike[str]) -> tuple[int, int, bool] | None:
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return info.st_dev, info.st_ino, stat.S_ISDIR(info.st_mode)


def check_output_not_input(
    output: str | os.PathLike[str] | None,
    inputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
    option: str = "-o",
) -> None:
    """Refuse an output path that would overwrite an input of the same run.

    ``inputs``: (what, path) pairs, e.g. ``[("A", a_file), ("B", b_file), ("--truth",
    truth)]``; None paths and missing files are skipped. The output is compared after
    following symbolic links, by device and inode (so hard links and other spellings of
    the same file count); a directory input (a ROS 2 bag) protects every file inside it.
    ``-`` (stdout) and outputs that do not exist yet never clash.

    Raises:
        AxxbError: ``<option> <output> is the same file as <what> (<input>); the run would
            overwrite its own input: write the result to another file``.
    """
    if output is None or str(output) in ("", "-"):
        return
    try:
        target = resolve_output(output)
    except AxxbError:
        return  # write_atomic reports the problem with the path itself
    if target.kind != "file":
        return
    mine = _input_identity(target.path)
    for what, source in inputs:
        if source is None or str(source) in ("", "-"):
            continue
        theirs = _input_identity(source)
        if theirs is None:
            continue
        clash = mine is not None and mine[:2] == theirs[:2]
        if not clash and theirs[2]:
            try:
                inside = os.path.realpath(source)
                clash = os.path.commonpath([inside, os.fspath(target.path)]) == inside
            except (OSError, ValueError):
                clash = False
            if clash:
                raise AxxbError(
                    f"{option} {output} is inside {what} ({source}), a bag directory read by "
                    "this run; write the result outside it"
                )
        if clash:
            raise AxxbError(
                f"{option} {output} is the same file as {what} ({source}); the run would "
                "overwrite its own input: write the result to another file"
            )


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
    if err.errno == errno.ENAMETOOLONG:
        return f"{path}: the path or a file name in it is too long; choose a shorter one"
    if err.errno == errno.EPIPE:
        return f"{path}: the reader closed the pipe before the output was written"
    if err.errno == errno.EBADF:
        return f"{path}: the file descriptor is closed; give -o a file name"
    return f"{path}: cannot write: {err.strerror or err}"


def _temp_prefix(name: str, directory: Path) -> str:
    """``.<name>.`` shortened so that the temporary name fits the file system's NAME_MAX."""
    room = _name_max(directory) - len(".") - len(".") - _TEMP_RANDOM - len(_TEMP_SUFFIX)
    shortened = name
    while len(os.fsencode(shortened)) > room:
        shortened = shortened[:-1]
    return f".{shortened}."


def _write_all(fd: int, payload: bytes) -> None:
    view = memoryview(payload)
    while view:
        written = os.write(fd, view)
        view = view[written:]


def _write_through(given: Path, target: OutputTarget, payload: bytes) -> Path:
    """Write to a character device, a FIFO or an open descriptor, without replacing it."""
    if target.kind == "fd":
        fd = target.fd if target.fd is not None else -1
        label = _FD_NAMES.get(fd, f"file descriptor {fd}")
        if fd in stdstreams.closed_standard_fds():
            raise AxxbError(
                f"{given}: {label} is closed; give -o a file name or do not close {label}"
            )
        if fd == 1:
            import sys

            try:
                if sys.stdout is not None:
                    sys.stdout.flush()
            except (OSError, ValueError):
                pass
        try:
            _write_all(fd, payload)
        except OSError as err:
            if err.errno == errno.EBADF:
                raise AxxbError(f"{given}: {label} is closed; give -o a file name") from None
            raise AxxbError(_os_error_message(given, err)) from None
        return given
    try:
        fd = os.open(target.path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0))
    except OSError as err:
        raise AxxbError(_os_error_message(given, err)) from None
    try:
        _write_all(fd, payload)
    except OSError as err:
        raise AxxbError(_os_error_message(given, err)) from None
    finally:
        os.close(fd)
    return given


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` to ``path`` all-or-nothing, never destroying what ``path`` names.

    A regular file or a missing path: the bytes go to a temporary file in the same
    directory (its name shortened to fit NAME_MAX), are flushed and fsynced, and the file
    is renamed over the destination (:func:`os.replace`, atomic on POSIX). On any failure
    (including KeyboardInterrupt) the temporary file is removed and the destination is
    left as it was. An existing file's permission bits (and, for root, its owner) are
    kept. A symbolic link is followed: the file it points to is replaced, the link stays.
    A character device (``/dev/null``), a FIFO or ``/dev/stdout`` (``/dev/fd/N``) is
    written through, never replaced. Directories, block devices and sockets are refused.

    Returns the path written (the link's target for a symbolic link).

    Raises:
        AxxbError: the directory does not exist, ``path`` is a directory, permission is
            denied, the disk is full, the name is too long, or any other OS error (one
            line naming ``path``).
    """
    given = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    target = resolve_output(given)
    if target.kind != "file":
        return _write_through(given, target, payload)
    dest = target.path
    parent = dest.parent
    if not parent.exists():
        raise AxxbError(f"{given}: directory {parent} does not exist; create it first")
    if not parent.is_dir():
        raise AxxbError(f"{given}: {parent} is not a directory")
    mode = _target_mode(dest)
    owner = _target_owner(dest)
    try:
        fd, tmp_name = tempfile.mkstemp(
            prefix=_temp_prefix(dest.name, parent), suffix=_TEMP_SUFFIX, dir=parent
        )
    except OSError as err:
        raise AxxbError(_os_error_message(given, err)) from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, mode)
        if owner is not None:
            try:
                os.chown(tmp, *owner)
            except OSError:
                pass
        os.replace(tmp, dest)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise AxxbError(_os_error_message(given, err)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(parent)
    return dest


def _target_owner(path: Path) -> tuple[int, int] | None:
    """(uid, gid) of an existing file when running as root (to keep it), else None."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return None
    try:
        info = path.stat()
    except OSError:
        return None
    return info.st_uid, info.st_gid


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


def stream_csv_bytes(stream: PoseStream, kind_line: bool | None = None) -> bytes:
    """The CSV of a stream as ASCII bytes: ``t,x,y,z,qx,qy,qz,qw`` rows at ``%.17g``.

    ``kind_line``: write ``# axxb kind: <stream.kind>`` as the first line; by default
    only for motion streams (a pose CSV then starts with its header, as other tools
    expect; the reader's default kind is poses). The quaternions are scipy's
    ``Rotation.from_matrix``; the rows are formatted by :func:`.floattext.format_rows`
    (vectorised, byte for byte Python's ``"%.17g" % v``).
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
    head = ("\n".join(lines) + "\n").encode("utf-8")
    return format_rows(table, prefix=head)


def stream_csv_text(stream: PoseStream, kind_line: bool | None = None) -> str:
    """The CSV text of a stream (:func:`stream_csv_bytes` as a string)."""
    return stream_csv_bytes(stream, kind_line).decode("utf-8")


def write_stream_csv(
    path: str | os.PathLike[str], stream: PoseStream, kind_line: bool | None = None
) -> Path:
    """Write ``stream`` atomically as CSV (see :func:`stream_csv_text`)."""
    return write_atomic(path, stream_csv_bytes(stream, kind_line))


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
