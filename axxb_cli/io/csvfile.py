"""Pose streams from text files: CSV / TUM / ETH / EuRoC rows and 4x4 / 3x4 matrix rows.

Accepted layouts (one pose per row, comma- or whitespace-separated, ``#`` lines are comments,
blank lines ignored, an optional header line):

- ``t x y z qx qy qz qw`` (8 values): ETH hand_eye_calibration and TUM conventions, Hamilton
  quaternion, scalar last (``quat_order="wxyz"`` for scalar first).
- EuRoC ground truth (``#timestamp, p_RS_R_x [m], ..., q_RS_w [], q_RS_x [], ...``): recognised
  from its header names, nanosecond stamps, ``q_w`` first; columns after the quaternion
  (velocities, biases) are ignored.
- Any header whose names identify the time, position and quaternion columns (``t,x,y,z,qx,qy,qz,qw``
  as written by ``axxb export``, ``timestamp tx ty tz qx qy qz qw`` as in TUM's comment line,
  ``rostopic echo -p`` names such as ``field.pose.position.x``); other columns are ignored.
- 17 values: ``t`` then a row-major 4x4 transform; 13 values: ``t`` then a row-major 3x4 [R | p].

Overrides:

- ``columns``: the file columns holding ``t, x, y, z`` and then the four quaternion components
  in ``quat_order`` order (default ``x y z w``), as a comma-separated string or a sequence; each
  entry is a 0-based column index or a header name, e.g. ``"0,1,2,3,4,5,6,7"`` or
  ``"time,px,py,pz,qw,qx,qy,qz"`` with ``quat_order="wxyz"``. Other columns are ignored.
- ``quat_order``: ``"xyzw"`` (default) or ``"wxyz"``; applies to the 8-value layout and to
  ``columns``. Named headers and EuRoC files name their quaternion components, so it is not
  needed (and not used) for them.
- ``kind``: ``"poses"`` or ``"motions"``. Files written by ``axxb simulate`` carry the comment
  line ``# axxb kind: motions`` (or ``poses``); any other file is ``"poses"``.

Time: seconds. EuRoC stamps, a ``[ns]`` / ``_ns`` unit on the time column's name (also ``[ms]``,
``[us]``, ``_ms``, ``_us``), and the ``rostopic echo -p`` stamp columns are converted from their
unit. A time column without a declared unit whose values are all beyond anything plausible in
seconds is taken to be epoch time in a finer unit, with a warning: ``|t| >= 1e17`` nanoseconds,
``>= 1e14`` microseconds, ``>= 1e11`` milliseconds.

Timestamp rule: rows are sorted by time with a stable sort; rows whose stamp exactly equals an
earlier row's stamp (after conversion to float64 seconds) are dropped, the first one in file
order kept. Both are reported in ``PoseStream.warnings`` with counts and the first line affected.

Rotation checks (tolerances are module constants):

- Quaternions: ``| |q| - 1 | <= QUAT_SILENT_TOL`` (1e-3, printing round-off) normalised silently;
  up to ``QUAT_REJECT_TOL`` (1e-2) normalised with a warning; beyond that the file is rejected
  with the line number and the norm (usually a wrong column order).
- Matrix rows: deviation ``d = max(max|R^T R - I|, |det R - 1|)`` of the rotation block.
  ``d <= ROT_SILENT_TOL`` (1e-3) projected to the nearest rotation silently, up to
  ``ROT_REJECT_TOL`` (1e-2) with a warning, beyond rejected with the line and ``d``. The last row
  of a 4x4 must be ``0 0 0 1`` within ``LAST_ROW_TOL`` (1e-6).

Every problem with the file raises :class:`axxb_cli.errors.AxxbError` with one line naming the
file and, where it applies, the 1-based line number (and column). Only regular files are read:
a FIFO, socket or device (``/dev/zero``) is refused before reading, as it could block or never
end.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from axxb_cli.core import stream as stream_bounds
from axxb_cli.core.stream import PoseStream, sort_and_deduplicate
from axxb_cli.errors import AxxbError
from axxb_cli.io import signatures
from axxb_cli.io.bulk.payloads import _allocate_populated

QUAT_SILENT_TOL = 1e-3
QUAT_REJECT_TOL = 1e-2
ROT_SILENT_TOL = 1e-3
ROT_REJECT_TOL = 1e-2
LAST_ROW_TOL = 1e-6
#: Largest position magnitude and |time| (s) accepted: core.stream's bounds for every reader.
MAX_POSITION = stream_bounds.MAX_POSITION
MAX_TIME_S = stream_bounds.MAX_TIME_S

QUAT_ORDERS = ("xyzw", "wxyz")
KINDS = ("poses", "motions")

#: Why a FIFO, socket or device is refused: reading it could block forever (a pipe nobody
#: writes to) or never end (``/dev/zero``); the reader also needs to read the file twice.
NOT_REGULAR_FILE = (
    "is not a regular file (a pipe, socket or device); save the data to a file and give its path"
)

QUAT_LAYOUT_HELP = "8 (t x y z qx qy qz qw), 13 (t + row-major 3x4) or 17 (t + row-major 4x4)"


_CONTROL_BYTES = re.compile(rb"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
_TEXT_BYTES = bytes([9, 10, 13, *range(0x20, 0x7F), *range(0x80, 0x100)])
_BLANKS = re.compile(r"[ \t]+")
_KIND_LINE = re.compile(r"^#\s*axxb\s+kind\s*[:=]\s*(\S*)\s*$", re.IGNORECASE)
_UNIT_SUFFIX = re.compile(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$")
_EUROC_POSITION = re.compile(r"^p_[a-z0-9_]+_([xyz])$")
_EUROC_QUATERNION = re.compile(r"^q_[a-z0-9_]+_([wxyz])$")

_UNIT_SCALE: dict[str, int] = {"s": 1, "sec": 1, "ms": 10**3, "us": 10**6, "µs": 10**6, "ns": 10**9}
_TIME_NAMES = {"t", "time", "timestamp", "stamp", "times", "sec", "secs", "seconds"}
_NS_TIME_NAMES = {"%time", "field.header.stamp"}  # rostopic echo -p
_POSITION_PREFIXES = ("", "t", "p", "pos", "position", "trans", "translation")
_QUATERNION_PREFIXES = ("q", "quat", "quaternion", "o", "orientation", "rotation")
_SEPARATORS = ("", "_", ".")
_ROLES = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass
class _Lines:
    """The file's lines split into header, data and comments."""

    data: list[str]  # stripped data lines, in file order
    numbers: np.ndarray  # (n,) 1-based file line number of each data line
    comma: bool  # comma-separated (else blanks)
    header: list[str] | None  # header names, from a header line or a header-like comment
    header_line: int | None
    header_is_comment: bool
    file_kind: str | None  # from "# axxb kind: ..."
    raw: bytes = b""  # the file's bytes, parsed directly when the data lines are contiguous
    #: values per data line, counted on the bytes by :func:`_split_lines_plain`; ``data``
    #: then holds only the data lines of the file's head (None: ``data`` is complete)
    counts: np.ndarray | None = None
    text: str = ""  # the file's text (the complete data lines are split from it if needed)

    @property
    def n(self) -> int:
        """The number of data lines."""
        return int(self.numbers.size)


@dataclass
class _Layout:
    """Which columns hold what."""

    msgtype: str  # "csv" | "euroc" | "csv-4x4" | "csv-3x4"
    n_columns: int
    t_column: int
    value_columns: list[int]  # x y z qx qy qz qw, or the 16 / 12 matrix entries
    t_scale: int | None  # ticks per second, None when the file does not say
    matrix: bool = False


def read_csv_stream(
    path: str | Path,
    columns: str | Sequence[int | str] | None = None,
    quat_order: str | None = None,
    kind: str | None = None,
) -> PoseStream:
    """Read a text pose file into a :class:`PoseStream` (layouts and rules: module docstring).

    Args:
        path: the file.
        columns: file columns of ``t, x, y, z`` and the quaternion (in ``quat_order`` order),
            as indices (0-based) or header names; None to detect the layout.
        quat_order: ``"xyzw"`` (default) or ``"wxyz"``.
        kind: ``"poses"`` or ``"motions"``; None to take it from a ``# axxb kind:`` line.

    Returns:
        The stream, sorted by time without duplicate stamps; ``msgtype`` is ``"csv"``,
        ``"euroc"``, ``"csv-4x4"`` or ``"csv-3x4"``.

    Raises:
        AxxbError: one line naming the file (and line) for anything wrong with the file.
    """
    name = str(path)
    order = _check_choice(quat_order or "xyzw", QUAT_ORDERS, "quaternion order", name)
    if kind is not None:
        _check_choice(kind, KINDS, "kind", name)
    warnings: list[str] = []
    raw, text = _read_file(Path(path), name, warnings)
    raw, text = _normalise_separators(raw, text, name, warnings)
    lines = _split_lines(raw, text, name)
    layout = _choose_layout(lines, columns, order, name)
    _check_counts(lines, layout.n_columns, name)
    table = _parse_table(lines, layout, name)
    t_raw = table[layout.t_column]
    values = np.column_stack([table[c] for c in layout.value_columns]).astype(
        np.float64, copy=False
    )
    t = _seconds(t_raw, layout.t_scale, layout.t_column, name, warnings)
    _check_magnitudes(t, values, layout, lines.numbers, name)
    if layout.matrix:
        poses = _poses_from_matrices(values, lines.numbers, name, warnings)
    else:
        poses = _poses_from_quaternions(values, lines.numbers, name, warnings)
    t, poses, order_warnings = sort_and_deduplicate(t, poses, name, lines.numbers, "row", "line")
    warnings.extend(order_warnings)
    return PoseStream(
        t=t,
        poses=poses,
        source=name,
        msgtype=layout.msgtype,
        kind=kind or lines.file_kind or "poses",
        warnings=warnings,
    )


def _check_choice(value: str, choices: tuple[str, ...], what: str, name: str) -> str:
    if value not in choices:
        raise AxxbError(f"{name}: unknown {what} {value!r}; use one of {', '.join(choices)}")
    return value


# --- bytes to lines ------------------------------------------------------------------------


def _utf16_codec(data: bytes) -> str | None:
    """ "utf-16" (byte-order mark), "utf-16-le" / "utf-16-be" (ASCII text with every other
    byte zero, as Windows tools write it), else None."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return "utf-16"
    head = data[:4096]
    if len(head) < 4 or len(head) % 2:
        head = head[: len(head) - len(head) % 2]
    if len(head) < 4:
        return None
    even, odd = head[0::2], head[1::2]
    if not odd.strip(b"\x00") and b"\x00" not in even:
        return "utf-16-le"
    if not even.strip(b"\x00") and b"\x00" not in odd:
        return "utf-16-be"
    return None


def _read_file(path: Path, name: str, warnings: list[str] | None = None) -> tuple[bytes, str]:
    """The file's bytes and text, checked to be non-empty text that is not a log.

    UTF-8 (with or without a byte-order mark) and UTF-16 (as Windows tools save "Unicode
    text") are read; the bytes returned are then the text's UTF-8 encoding.
    """
    try:
        if path.exists() and not path.is_dir() and not path.is_file():
            raise AxxbError(f"{name}: {NOT_REGULAR_FILE}")
        data = path.read_bytes()
    except FileNotFoundError:
        raise AxxbError(f"{name}: no such file; check the path") from None
    except IsADirectoryError:
        raise AxxbError(
            f"{name}: is a directory, not a CSV file; give the path of a file"
        ) from None
    except PermissionError:
        raise AxxbError(
            f"{name}: cannot read the file (permission denied); check its permissions"
        ) from None
    except OSError as exc:
        raise AxxbError(f"{name}: cannot read the file ({exc.strerror or exc})") from None
    if not data:
        raise AxxbError(f"{name}: the file is empty; expected rows of t x y z qx qy qz qw")
    codec = _utf16_codec(data)
    if codec is not None:
        try:
            text = data.decode(codec)
        except UnicodeDecodeError as exc:
            raise AxxbError(
                f"{name}: looks like UTF-16 text but byte {exc.start} does not decode "
                f"({exc.reason}); save the file as UTF-8"
            ) from None
        text = text.lstrip("\ufeff")
        if warnings is not None:
            warnings.append(f"{name}: read as UTF-16 text ({codec.upper()})")
        data = text.encode("utf-8")
        if _CONTROL_BYTES.search(data) is None:
            return data, text
    claimed = signatures.claimed(data)
    if claimed is not None:
        raise AxxbError(
            f"{name}: starts like a {claimed.description}, not a CSV file; if it is a log, its "
            "header is damaged or of an unsupported version (axxb_cli.read_stream and "
            "`axxb solve` read intact logs)"
        )
    control = _CONTROL_BYTES.search(data) if data.translate(None, _TEXT_BYTES) else None
    if control is not None:
        line = data.count(b"\n", 0, control.start()) + 1
        raise AxxbError(
            f"{name}: line {line}: binary content (byte 0x{data[control.start()]:02x} at offset "
            f"{control.start()}); expected a text CSV file"
        )
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise AxxbError(
            f"{name}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); a binary file, or save it as UTF-8"
        ) from None
    return data, text


_DECIMAL_COMMA_NUMBER = re.compile(r"^[-+]?\d+(,\d+)?([eE][-+]?\d+)?$")


def _transform_data_lines(text: str, change: Callable[[str], str]) -> str:
    """``change(line)`` applied to every line that is not a ``#`` comment."""
    return "\n".join(
        line if line.lstrip(" \t").startswith("#") else change(line) for line in text.split("\n")
    )


def _first_data_lines(text: str, count: int) -> list[str]:
    """The first ``count`` stripped lines that are neither blank nor ``#`` comments."""
    found: list[str] = []
    start = 0
    while len(found) < count and start <= len(text):
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        line = text[start:end].strip(" \t\r")
        if line and line[0] != "#":
            found.append(line)
        start = end + 1
    return found


def _normalise_separators(
    raw: bytes, text: str, name: str, warnings: list[str]
) -> tuple[bytes, str]:
    """Quoted cells, semicolon separators and decimal commas turned into plain CSV.

    * ``"1.5","2.0"``: the quotes are removed (spreadsheet exports quote every cell).
    * ``1.5;2.0;...``: semicolons read as the separator.
    * ``1,5;2,0;...`` (semicolons and no decimal point in any number) and ``1,5 2,0 ...``
      (whitespace-separated, every value a decimal-comma number): the commas are read as
      decimal points, with a warning. Semicolons with decimal points *and* commas in the
      numbers are ambiguous and refused with a message about the separator.
    """
    head = _first_data_lines(text, 3)
    if not head:
        return raw, text
    sample = next((line for line in head if any(c.isdigit() for c in line)), head[0])
    if '"' not in sample and ";" not in sample and "," not in sample:
        return raw, text  # whitespace-separated with decimal points: the common case
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    changed = False
    if '"' in sample:
        text = _transform_data_lines(text, lambda line: line.replace('"', ""))
        sample = sample.replace('"', "")
        changed = True
    if ";" in sample:
        body = [line for line in text.split("\n") if line.strip(" \t")[:1] not in ("", "#")]
        if not any(_is_number(c.strip()) for c in body[0].split(";")):
            body = body[1:]  # the header
        if any("," in row for row in body):
            if any("." in row for row in body):
                raise AxxbError(
                    f"{name}: semicolon-separated values with both decimal points and commas "
                    "in the numbers; the separator is ambiguous: save the file with comma "
                    "separators and decimal points"
                )
            text = _transform_data_lines(
                text, lambda line: line.replace(",", ".").replace(";", ",")
            )
            warnings.append(
                f"{name}: semicolon-separated values with decimal commas; the commas were "
                "read as decimal points"
            )
        else:
            text = _transform_data_lines(text, lambda line: line.replace(";", ","))
        changed = True
    elif "," in sample:
        blank_tokens = _BLANKS.split(sample)
        if (
            len(blank_tokens) in (8, 13, 17)
            and sample.count(",") + 1 not in (8, 13, 17)
            and all(_DECIMAL_COMMA_NUMBER.match(token) for token in blank_tokens)
        ):
            text = _transform_data_lines(text, lambda line: line.replace(",", "."))
            warnings.append(
                f"{name}: whitespace-separated values with decimal commas; the commas were "
                "read as decimal points"
            )
            changed = True
    if not changed:
        return raw, text
    return text.encode("utf-8"), text


def _tokens(line: str, comma: bool) -> list[str]:
    if comma:
        return [token.strip(" \t") for token in line.split(",")]
    return _BLANKS.split(line.strip(" \t"))


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


#: Files from this size on are split by :func:`_split_lines_plain` when they qualify.
PLAIN_MIN_BYTES = 1 << 20
#: The head (comments, header, first data line) it hands to the line-by-line split.
PLAIN_HEAD_LINES = 1000


def _split_lines(raw: bytes, text: str, name: str) -> _Lines:
    """Separate comments, the header and the data lines, keeping file line numbers.

    Large files whose data lines follow one another to the end (the common case) are
    split on the bytes (:func:`_split_lines_plain`); any other file line by line
    (:func:`_split_all_lines`). Both give the same header, data line numbers and value
    counts per line.
    """
    plain = _split_lines_plain(raw, text, name)
    return plain if plain is not None else _split_all_lines(raw, text, name)


def _positions(buffer: np.ndarray, byte: int, block: int = 1 << 20) -> np.ndarray:
    """Offsets of ``byte`` in ``buffer``, a block at a time (no buffer-sized temporary)."""
    mask = np.empty(min(block, buffer.size), dtype=bool)
    found = [np.zeros(0, dtype=np.int64)]
    for begin in range(0, buffer.size, block):
        part = buffer[begin : begin + block]
        np.equal(part, byte, out=mask[: part.size])
        found.append(np.flatnonzero(mask[: part.size]) + begin)
    return np.concatenate(found)


def _line_starts(buffer: np.ndarray) -> np.ndarray:
    """Byte offset of each line's first byte (the lines of ``text.split("\n")``, the
    empty one after a final newline left out)."""
    newlines = _positions(buffer, ord("\n"))
    starts = np.empty(newlines.size + 1, dtype=np.int64)
    starts[0] = 0
    starts[1:] = newlines + 1
    return starts[:-1] if starts[-1] == buffer.size else starts


def _values_per_line(buffer: np.ndarray, starts: np.ndarray, comma: bool) -> np.ndarray:
    """Values on each line from ``starts`` (lines without leading blanks): separators + 1
    (commas), or the number of fields (runs of non-blanks: spaces and tabs)."""
    if comma:
        marks = _positions(buffer, ord(","))
    else:
        blank = (buffer == ord(" ")) | (buffer == ord("\t"))
        field = ~blank & (buffer != ord("\n"))
        marks = np.flatnonzero(field[1:] & blank[:-1]) + 1  # a field after a blank
        del blank, field
    bounds = np.empty(starts.size + 1, dtype=np.int64)
    bounds[:-1] = starts
    bounds[-1] = buffer.size
    return np.diff(np.searchsorted(marks, bounds)) + 1


def _split_lines_plain(raw: bytes, text: str, name: str) -> _Lines | None:
    """The line split of a large file whose data lines run to its end, on the bytes.

    Qualifies: at least :data:`PLAIN_MIN_BYTES`, no carriage return, and every line
    after the first :data:`PLAIN_HEAD_LINES` starting with neither a blank, a ``#`` nor
    the end of the line (no comments, blank or indented lines among the data). The head
    up to the last line that does not qualify, plus two lines (the header and the first
    data line), is split line by line (:func:`_split_all_lines`: header, comments, the
    ``# axxb kind:`` line); the values per data line are counted on the bytes. None when
    the file does not qualify (the caller splits it line by line).
    """
    if len(raw) < PLAIN_MIN_BYTES or b"\r" in raw:
        return None
    buffer = np.frombuffer(raw, dtype=np.uint8)
    starts = _line_starts(buffer)
    first = buffer[starts]
    odd = np.flatnonzero(
        (first == ord("#")) | (first == ord(" ")) | (first == ord("\t")) | (first == ord("\n"))
    )
    head_lines = (int(odd[-1]) + 1 if odd.size else 0) + 2
    if head_lines > PLAIN_HEAD_LINES or head_lines >= starts.size:
        return None
    head_bytes = raw[: starts[head_lines]]
    head = _split_all_lines(head_bytes, head_bytes.decode("utf-8-sig"), name)
    first_data = int(head.numbers[0])  # 1-based
    if head.numbers[-1] != head_lines or head.numbers.size != head_lines - first_data + 1:
        return None  # data lines of the head not contiguous up to its end
    counts = _values_per_line(buffer, starts[first_data - 1 :], head.comma)
    return _Lines(
        data=head.data,
        numbers=np.arange(first_data, starts.size + 1, dtype=np.int64),
        comma=head.comma,
        header=head.header,
        header_line=head.header_line,
        header_is_comment=head.header_is_comment,
        file_kind=head.file_kind,
        raw=raw,
        counts=counts,
        text=text,
    )


def _split_all_lines(raw: bytes, text: str, name: str) -> _Lines:
    """Separate comments, the header and the data lines, keeping file line numbers."""
    if "\r" in text:  # CR LF and lone CR end lines too, as for pandas
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    stripped = [line.strip(" \t") for line in text.split("\n")]
    content = [i for i, line in enumerate(stripped) if line and line[0] != "#"]
    file_kind = None
    for line in stripped:
        match = _KIND_LINE.match(line) if line.startswith("#") else None
        if match:
            file_kind = _check_choice(match.group(1).lower(), KINDS, "'# axxb kind:' value", name)
    if not content:
        raise AxxbError(f"{name}: no data rows (only comments or blank lines)")
    header: list[str] | None = None
    header_line: int | None = None
    header_is_comment = False
    first = stripped[content[0]]
    first_tokens = _tokens(first, "," in first)
    if not any(_is_number(token) for token in first_tokens):
        header, header_line = first_tokens, content[0] + 1
        content = content[1:]
        if not content:
            raise AxxbError(f"{name}: only a header on line {header_line}, no data rows")
    data = [stripped[i] for i in content]
    comma = "," in data[0]
    if header is None:
        # A header written as a comment directly above the data (TUM, EuRoC).
        above_index = content[0] - 1
        while above_index >= 0 and not stripped[above_index]:
            above_index -= 1
        above = stripped[above_index] if above_index >= 0 else ""
        if above.startswith("#"):
            names = _tokens(above.lstrip("#"), "," in above)
            if len(names) == len(_tokens(data[0], comma)) and _named_roles(names) is not None:
                header, header_line, header_is_comment = names, above_index + 1, True
    return _Lines(
        data=data,
        numbers=np.asarray(content, dtype=np.int64) + 1,
        comma=comma,
        header=header,
        header_line=header_line,
        header_is_comment=header_is_comment,
        file_kind=file_kind,
        raw=raw,
        text=text,
    )


# --- layout ----------------------------------------------------------------------------------


def _split_unit(raw: str) -> tuple[str, int | None]:
    """(normalised name, ticks per second or None) of a header name like ``t [ns]``."""
    base = raw.strip().lower()
    scale: int | None = None
    match = _UNIT_SUFFIX.match(base)
    if match:
        base, unit = match.group(1).strip(), match.group(2).strip()
        scale = _UNIT_SCALE.get(unit)
    if base in _NS_TIME_NAMES:
        return base, 10**9
    base = base.lstrip("#%").strip()
    for unit, ticks in _UNIT_SCALE.items():
        if base.endswith("_" + unit) and base[: -len(unit) - 1] in _TIME_NAMES:
            return base[: -len(unit) - 1], ticks
    return base, scale


def _role_of(raw: str) -> tuple[str, int, bool, int | None] | None:
    """(role, priority, is_euroc, time scale) of a header name, or None."""
    base, scale = _split_unit(raw)
    if base in _TIME_NAMES or base == "field.header.stamp":
        return "t", 0 if base.endswith("header.stamp") else 1, False, scale
    if base == "%time":
        return "t", 2, False, scale
    match = _EUROC_POSITION.match(base)
    if match:
        return match.group(1), 1, True, None
    match = _EUROC_QUATERNION.match(base)
    if match:
        return "q" + match.group(1), 1, True, None
    for axis in "xyz":
        if base.endswith((".position." + axis, ".translation." + axis)):
            return axis, 1, False, None
        if base in {p + s + axis for p in _POSITION_PREFIXES for s in _SEPARATORS}:
            return axis, 0, False, None
    for axis in "xyzw":
        if base.endswith((".orientation." + axis, ".rotation." + axis)):
            return "q" + axis, 1, False, None
        if base in {p + s + axis for p in _QUATERNION_PREFIXES for s in _SEPARATORS}:
            return "q" + axis, 0, False, None
    return None


def _named_roles(names: Sequence[str]) -> tuple[dict[str, int], bool, int | None] | None:
    """(role -> column, is EuRoC, time scale) when the names identify all 8 roles, else None."""
    best: dict[str, tuple[int, int]] = {}
    euroc = False
    t_scale: int | None = None
    for column, raw in enumerate(names):
        found = _role_of(raw)
        if found is None:
            continue
        role, priority, is_euroc, scale = found
        if role not in best or priority < best[role][0]:
            best[role] = (priority, column)
            if role == "t":
                t_scale = scale
        euroc = euroc or is_euroc
    if any(role not in best for role in _ROLES):
        return None
    mapping = {role: best[role][1] for role in _ROLES}
    if euroc and t_scale is None:
        t_scale = 10**9
    return mapping, euroc, t_scale


def _parse_columns_spec(
    spec: str | Sequence[int | str], lines: _Lines, n_columns: int, order: str, name: str
) -> list[int]:
    """File column indices of t, x, y, z and the quaternion components in ``order``."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    items = [item.strip() if isinstance(item, str) else item for item in items]
    wanted = f"t, x, y, z, q{order[0]}, q{order[1]}, q{order[2]}, q{order[3]}"
    if len(items) != 8:
        raise AxxbError(f"{name}: --columns needs 8 entries ({wanted}), got {len(items)}: {spec!r}")
    indices: list[int] = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int | str):
            raise AxxbError(f"{name}: --columns entry {item!r} is not a column index or name")
        if isinstance(item, int) or (item.isascii() and item.isdigit()):
            index = int(item)
            if not 0 <= index < n_columns:
                raise AxxbError(
                    f"{name}: --columns index {index} is out of range: rows have {n_columns} "
                    f"values (indices 0 to {n_columns - 1})"
                )
        else:
            index = _find_header_name(item, lines, name)
        if index in indices:
            raise AxxbError(f"{name}: --columns uses column {item!r} twice ({spec!r})")
        indices.append(index)
    return indices


def _fold(header_name: str) -> str:
    """A header name compared loosely: lower case, without leading ``#`` / ``%``."""
    return header_name.strip().lower().lstrip("#%").strip()


def _find_header_name(item: str, lines: _Lines, name: str) -> int:
    if lines.header is None:
        raise AxxbError(
            f"{name}: --columns names {item!r} but the file has no header; use 0-based indices"
        )
    if item in lines.header:
        return lines.header.index(item)
    folded = [_fold(h) for h in lines.header]
    if _fold(item) in folded:
        return folded.index(_fold(item))
    shown = ", ".join(lines.header[:20])
    raise AxxbError(f"{name}: --columns name {item!r} is not in the header ({shown})")


def _choose_layout(
    lines: _Lines, columns: str | Sequence[int | str] | None, order: str, name: str
) -> _Layout:
    n_columns = len(lines.header) if lines.header else len(_tokens(lines.data[0], lines.comma))
    named = _named_roles(lines.header) if lines.header else None
    if columns is not None:
        indices = _parse_columns_spec(columns, lines, n_columns, order, name)
        t_scale = _split_unit(lines.header[indices[0]])[1] if lines.header else None
        quaternion = dict(zip(order, indices[4:], strict=True))
        values = indices[1:4] + [quaternion[a] for a in "xyzw"]
        return _Layout("csv", n_columns, indices[0], values, t_scale)
    if named is not None:
        mapping, euroc, t_scale = named
        values = [mapping[role] for role in _ROLES[1:]]
        return _Layout("euroc" if euroc else "csv", n_columns, mapping["t"], values, t_scale)
    if n_columns == 8:
        quaternion = dict(zip(order, range(4, 8), strict=True))
        values = [1, 2, 3] + [quaternion[a] for a in "xyzw"]
        return _Layout("csv", 8, 0, values, None)
    if n_columns in (13, 17):
        msgtype = "csv-4x4" if n_columns == 17 else "csv-3x4"
        return _Layout(msgtype, n_columns, 0, list(range(1, n_columns)), None, matrix=True)
    where = (
        f"the header on line {lines.header_line} has {n_columns} name(s), not recognised as "
        "t x y z qx qy qz qw"
        if lines.header
        else f"line {lines.numbers[0]} has {n_columns} values"
    )
    hint = ""
    if n_columns in (12, 16):
        hint = f" ({n_columns} values look like a {'4x4' if n_columns == 16 else '3x4'} pose "
        hint += "without a time column: add one)"
    raise AxxbError(
        f"{name}: {where}; expected {QUAT_LAYOUT_HELP}{hint}, or name the columns with --columns"
    )


# --- cells -----------------------------------------------------------------------------------


def _column_roles(layout: _Layout) -> dict[int, str]:
    """What each used file column holds, for messages: time, position x, quaternion w, ..."""
    roles = {layout.t_column: "time"}
    if layout.matrix:
        for k, column in enumerate(layout.value_columns):
            row, col = divmod(k, 4)
            if row == 3:
                roles[column] = f"last row entry {col + 1}"
            elif col == 3:
                roles[column] = f"translation {'xyz'[row]}"
            else:
                roles[column] = f"rotation entry ({row + 1},{col + 1})"
    else:
        names = ["position x", "position y", "position z"]
        names += ["quaternion x", "quaternion y", "quaternion z", "quaternion w"]
        roles.update(zip(layout.value_columns, names, strict=True))
    return roles


def _check_magnitudes(
    t: np.ndarray, values: np.ndarray, layout: _Layout, numbers: np.ndarray, name: str
) -> None:
    """Times within MAX_TIME_S and positions within MAX_POSITION, else the first bad cell."""
    late = np.flatnonzero(np.abs(t) > MAX_TIME_S)
    if late.size:
        row = int(late[0])
        raise AxxbError(
            f"{name}: line {numbers[row]}, column {layout.t_column + 1} (time): {t[row]:.6g} s "
            f"is beyond {MAX_TIME_S:g} s; check the time column and its unit (name it e.g. "
            "'t [ns]' for nanoseconds)"
        )
    if layout.matrix:
        position_indices = [3, 7, 11]
    else:
        position_indices = [0, 1, 2]
    positions = values[:, position_indices]
    far = np.flatnonzero(np.any(np.abs(positions) > MAX_POSITION, axis=1))
    if far.size:
        row = int(far[0])
        axis = int(np.flatnonzero(np.abs(positions[row]) > MAX_POSITION)[0])
        column = layout.value_columns[position_indices[axis]]
        role = _column_roles(layout)[column]
        value = positions[row, axis]
        raise AxxbError(
            f"{name}: line {numbers[row]}, column {column + 1} ({role}): {value:.6g} is beyond "
            f"{MAX_POSITION:g} in magnitude; check the columns (--columns) and the length unit"
        )


def _check_counts(lines: _Lines, expected: int, name: str) -> None:
    """Every data line has ``expected`` values, or an error naming the first line that has not."""
    if lines.counts is not None:
        counts = lines.counts
    elif lines.comma:
        counts = np.fromiter(
            (line.count(",") + 1 for line in lines.data), np.int64, len(lines.data)
        )
    elif lines.raw.isascii():  # no Unicode blanks and no control bytes: str.split == [ \t]+
        counts = np.fromiter((len(line.split()) for line in lines.data), np.int64, len(lines.data))
    else:
        counts = np.fromiter(
            (len(_BLANKS.split(line)) for line in lines.data), np.int64, len(lines.data)
        )
    wrong = np.flatnonzero(counts != expected)
    if wrong.size:
        row = int(wrong[0])
        basis = (
            f"as in the header on line {lines.header_line}"
            if lines.header and not lines.header_is_comment
            else f"as on line {lines.numbers[0]}"
        )
        separator = "comma" if lines.comma else "whitespace"
        raise AxxbError(
            f"{name}: line {lines.numbers[row]}: expected {expected} {separator}-separated values "
            f"({basis}), found {counts[row]}"
        )


def _parse_table(lines: _Lines, layout: _Layout, name: str) -> dict[int, np.ndarray]:
    """The used columns as numeric arrays (time column may stay integer)."""
    used = sorted({layout.t_column, *layout.value_columns})
    n = lines.n
    first, last = int(lines.numbers[0]), int(lines.numbers[-1])
    frame = None
    if last - first + 1 == n:  # no comment or blank line among the data: parse the file itself
        frame = _read_frame(io.BytesIO(lines.raw), lines.comma, used, first - 1, n, name)
    if frame is None or frame.shape[0] != n:
        data = lines.data if lines.counts is None else _split_all_lines(b"", lines.text, name).data
        joined = io.BytesIO("\n".join(data).encode("utf-8"))
        frame = _read_frame(joined, lines.comma, used, 0, n, name)
    if frame.shape[0] != n:  # pragma: no cover - guarded by the line checks
        raise AxxbError(f"{name}: cannot parse the rows (read {frame.shape[0]} of {n})")
    table: dict[int, np.ndarray] = {}
    roles = _column_roles(layout)
    for column in used:
        table[column] = _numeric_column(
            frame[column], column, lines.numbers, name, roles.get(column)
        )
    return table


def _read_frame(
    source: io.BytesIO, comma: bool, used: list[int], skip: int, n: int, name: str
) -> pd.DataFrame:
    """pandas' C parser on ``n`` rows after ``skip`` lines, every cell kept as written."""
    try:
        return pd.read_csv(
            source,
            header=None,
            sep="," if comma else r"\s+",
            skipinitialspace=comma,
            usecols=used,
            skiprows=skip,
            nrows=n,
            na_filter=False,
            quoting=csv.QUOTE_NONE,
            engine="c",
        )
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise AxxbError(f"{name}: cannot parse the rows ({first})") from None


def _numeric_column(
    series: pd.Series, column: int, numbers: np.ndarray, name: str, role: str | None = None
) -> np.ndarray:
    """A column as int64 or float64, or an error naming the first bad cell's line and column
    (and what the column holds, ``role``: "position x", "quaternion w", "time")."""
    where = f"column {column + 1} ({role})" if role else f"column {column + 1}"
    dtype = series.dtype
    if isinstance(dtype, np.dtype) and dtype.kind in "iuf":
        values = series.to_numpy()
    else:
        text = series.astype(str)
        converted = pd.to_numeric(text.str.strip(), errors="coerce")
        bad = np.flatnonzero(converted.isna().to_numpy())
        if bad.size:
            row = int(bad[0])
            cell = text.iloc[row]
            shown = cell if len(cell) <= 24 else cell[:21] + "..."
            what = "NaN (not a number)" if _is_number(cell) else "not a number"
            raise AxxbError(
                f"{name}: line {numbers[row]}, {where}: {shown!r} is {what}; "
                "every cell used must be a finite number"
            )
        values = converted.to_numpy()
    if values.dtype.kind == "u":
        values = values.astype(np.float64)
    if values.dtype.kind == "f":
        infinite = np.flatnonzero(~np.isfinite(values))
        if infinite.size:
            row = int(infinite[0])
            raise AxxbError(
                f"{name}: line {numbers[row]}, {where}: value {values[row]} is not "
                "finite (NaN or inf); fix or remove the row"
            )
    return values


def _seconds(
    raw: np.ndarray, scale: int | None, column: int, name: str, warnings: list[str]
) -> np.ndarray:
    """Time column in float64 seconds (integer ticks split to keep precision)."""
    if scale is None:
        smallest = float(np.min(np.abs(raw.astype(np.float64))))
        for threshold, ticks, unit in (
            (1e17, 10**9, "ns"),
            (1e14, 10**6, "us"),
            (1e11, 10**3, "ms"),
        ):
            if smallest >= threshold:
                scale = ticks
                warnings.append(
                    f"{name}: time column {column + 1} has no unit and values >= {threshold:g}: "
                    f"read as {unit} (name it e.g. 't [{unit}]' to say so)"
                )
                break
        else:
            scale = 1
    if scale == 1:
        return raw.astype(np.float64)
    if raw.dtype.kind == "i":
        whole, rest = np.divmod(raw, scale)
        return whole.astype(np.float64) + rest.astype(np.float64) / scale
    return raw.astype(np.float64) / scale


# --- poses -----------------------------------------------------------------------------------


def _poses_from_quaternions(
    values: np.ndarray, numbers: np.ndarray, name: str, warnings: list[str]
) -> np.ndarray:
    """(n, 4, 4) from rows x y z qx qy qz qw, with the norm checks of the module docstring."""
    quaternions = values[:, 3:7]
    norms = np.linalg.norm(quaternions, axis=1)
    deviation = np.abs(norms - 1.0)
    far = np.flatnonzero(deviation > QUAT_REJECT_TOL)
    if far.size:
        row = int(far[0])
        raise AxxbError(
            f"{name}: line {numbers[row]}: quaternion norm {norms[row]:.6g} is far from 1 "
            f"(tolerance {QUAT_REJECT_TOL:g}); check the column order (t x y z qx qy qz qw) "
            "or give --quat-order / --columns"
        )
    off = np.flatnonzero(deviation > QUAT_SILENT_TOL)
    if off.size:
        worst = int(off[np.argmax(deviation[off])])
        warnings.append(
            f"{name}: {off.size} quaternion(s) with | |q| - 1 | > {QUAT_SILENT_TOL:g} normalised "
            f"(worst norm {norms[worst]:.6g} on line {numbers[worst]})"
        )
    # Mapped in one go (a fresh 128 MB array faulted in page by page costs more than the
    # rotations), every entry written below.
    poses = _allocate_populated((values.shape[0], 4, 4))
    poses[:, :3, :3] = Rotation.from_quat(quaternions / norms[:, None]).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    poses[:, 3, :3] = 0.0
    poses[:, 3, 3] = 1.0
    return poses


def _poses_from_matrices(
    values: np.ndarray, numbers: np.ndarray, name: str, warnings: list[str]
) -> np.ndarray:
    """(n, 4, 4) from row-major 4x4 (16 values) or 3x4 (12 values) rows, checked to be rigid."""
    n = values.shape[0]
    poses = np.zeros((n, 4, 4))
    if values.shape[1] == 16:
        given = values.reshape(n, 4, 4)
        last = np.max(np.abs(given[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])), axis=1)
        bad = np.flatnonzero(last > LAST_ROW_TOL)
        if bad.size:
            row = int(bad[0])
            shown = " ".join(f"{v:.6g}" for v in given[row, 3])
            raise AxxbError(
                f"{name}: line {numbers[row]}: last row of the 4x4 is [{shown}], expected 0 0 0 1; "
                "not a rigid transform (is the matrix row-major?)"
            )
        poses[:, :3, :] = given[:, :3, :]
    else:
        poses[:, :3, :] = values.reshape(n, 3, 4)
    poses[:, 3, 3] = 1.0
    rotations = poses[:, :3, :3]
    gram = np.einsum("nji,njk->nik", rotations, rotations) - np.eye(3)
    determinants = np.linalg.det(rotations)
    deviation = np.maximum(np.max(np.abs(gram), axis=(1, 2)), np.abs(determinants - 1.0))
    far = np.flatnonzero(deviation > ROT_REJECT_TOL)
    if far.size:
        row = int(far[0])
        raise AxxbError(
            f"{name}: line {numbers[row]}: the rotation block is not a rotation "
            f"(max |R^T R - I| / |det R - 1| = {deviation[row]:.3g}, det {determinants[row]:.6g}, "
            f"tolerance {ROT_REJECT_TOL:g}); not a rigid transform"
        )
    off = np.flatnonzero(deviation > ROT_SILENT_TOL)
    if off.size:
        worst = int(off[np.argmax(deviation[off])])
        warnings.append(
            f"{name}: {off.size} rotation block(s) off orthonormal by more than {ROT_SILENT_TOL:g} "
            f"projected to the nearest rotation (worst {deviation[worst]:.3g} on line "
            f"{numbers[worst]})"
        )
    inexact = np.flatnonzero(deviation > 1e-12)
    if inexact.size:
        u, _, vt = np.linalg.svd(rotations[inexact])
        sign = np.sign(np.linalg.det(u @ vt))
        u[:, :, 2] *= sign[:, None]
        poses[inexact, :3, :3] = u @ vt
    return poses
