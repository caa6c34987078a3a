"""Rows of float64 as ``%.17g`` text, vectorised: the bytes Python's ``"%.17g" % v`` gives.

``axxb export`` writes up to millions of rows of eight doubles; formatting each value in
Python (``f"{v:.17g}"``) costs ~0.4 us a value. :func:`format_rows` builds the same text
column-wise over a 2-D array in chunks, with numpy only:

1. **The 17 significant digits.** For ``a = |v|`` with decimal exponent ``d`` (from
   ``log10``, corrected below) the digits are the integer ``N = round(a * 10^(16 - d))``,
   ``10^16 <= N < 10^17``. The product is computed to about 106 bits: ``10^p`` is held as
   a double-double ``P_hi + P_lo`` (from exact rationals), ``a * P_hi`` is split exactly
   into ``h + l`` by Dekker's product (Veltkamp splitting; Dekker, "A floating-point
   technique for extending the available precision", Numer. Math. 18, 1971), and
   ``a * P_lo`` is added to ``l``. The absolute error of ``h + l + a * P_lo`` is below
   ``1e-14`` while ``N`` is below ``10^17``, so rounding it to the nearest integer is
   exact unless its fraction lies within :data:`TIE_MARGIN` of one half.
2. **Exponent correction.** When ``N`` falls outside ``[10^16, 10^17)`` (``log10``
   rounded across a power of ten, or the rounding carried into a new digit) the value is
   redone with ``d -+ 1``; this gives the exponent of the *rounded* value, which is the
   one ``%g`` uses to choose between fixed and exponential notation.
3. **Text.** ``%g`` with precision 17: fixed notation when ``-4 <= d < 17``, else
   ``d.dddde+XX`` (at least two exponent digits); trailing zeros and a trailing point are
   removed; ``-0`` for negative zero. Each value's text is assembled in five 64-bit
   words (40 bytes: sign and leading ``0.000``; the shown digits with the point inserted
   by a one-byte shift of the digits after it; exponent and separator) from small lookup
   tables; unused bytes are zero and are dropped at the end, so no per-value loop or
   variable-length shifting is needed.

A value this path does not decide exactly (a near tie, a magnitude outside
``[1e-200, 1e200]``, NaN or an infinity) is formatted by Python's ``%`` operator on its
own, so the output is always exactly Python's. The tests compare both on random bit
patterns (every magnitude), ties, powers of ten and their neighbours.

Measured (2-core VM, in one process): 720k rows of eight values in 0.9-1.0 s CPU against
4.3 s for ``",".join(f"{v:.17g}" ...)`` per row.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np

#: Rows formatted per chunk (bounds the temporaries: 40 bytes and a few words a value).
CHUNK_ROWS = 4096
#: Fractions of N within this distance of 1/2 are left to Python (the computed product's
#: error is below 1e-14, so every other value rounds exactly).
TIE_MARGIN = 1e-9
#: Magnitudes handled by the vectorised path (keeps 10^p, the Veltkamp split and the
#: products far from overflow and underflow); others are left to Python.
LOWEST, HIGHEST = 1e-200, 1e200
_P_MIN, _P_MAX = -220, 220
_SPLITTER = 134217729.0  # 2**27 + 1
_SLOT = 40  # bytes per value: prefix word, three digit words, suffix word
_E_OFFSET = 400  # exponent d -> suffix table index d + _E_OFFSET (0: fixed notation)
_U64 = np.uint64


@lru_cache(maxsize=1)
def _powers_of_ten() -> tuple[np.ndarray, np.ndarray]:
    """10^p for p in [_P_MIN, _P_MAX] as double-doubles (hi, lo), from exact rationals."""
    hi = np.empty(_P_MAX - _P_MIN + 1)
    lo = np.empty_like(hi)
    for i, p in enumerate(range(_P_MIN, _P_MAX + 1)):
        exact = Fraction(10) ** p
        hi[i] = float(exact)
        lo[i] = float(exact - Fraction(hi[i]))
    return hi, lo


def _word(text: bytes) -> int:
    """Up to 8 bytes as one little-endian word (byte 0 = the first character)."""
    return int.from_bytes(text.ljust(8, b"\0"), "little")


@dataclass(frozen=True)
class _Tables:
    """Lookup tables of the text assembly (words are little-endian: byte 0 first)."""

    digits4: np.ndarray  # (10000,) uint64: the four ASCII digits of 0000..9999
    trailing4: np.ndarray  # (10000,) int64: trailing zero digits of each (4 for 0)
    low: tuple[np.ndarray, ...]  # 3 x (25,) uint64: bytes j < s of 24 bytes set, by s
    point: tuple[np.ndarray, ...]  # 3 x (19,) uint64: "." at byte s (s = 18: none)
    prefix: np.ndarray  # (10,) uint64: [-][0.][zeros] by 5 * negative + (-d if small)
    suffix: np.ndarray  # (2 * 801,) uint64: [e][sign][digits][sep] by 801 * last column + d


@lru_cache(maxsize=1)
def _tables() -> _Tables:
    n = np.arange(10000)
    chars = np.stack([n // 1000, n // 100 % 10, n // 10 % 10, n % 10], axis=1) + ord("0")
    digits4 = (chars.astype(_U64) << (np.arange(4, dtype=_U64) * _U64(8))).sum(axis=1)
    trailing4 = np.array([4] + [len(str(i)) - len(str(i).rstrip("0")) for i in range(1, 10000)])
    low = np.zeros((3, 25), dtype=_U64)
    point = np.zeros((3, 19), dtype=_U64)
    for at in range(25):
        mask = (b"\xff" * at).ljust(24, b"\0")
        low[:, at] = [_word(mask[i : i + 8]) for i in (0, 8, 16)]
    for at in range(18):
        text = (b"\0" * at + b".").ljust(24, b"\0")
        point[:, at] = [_word(text[i : i + 8]) for i in (0, 8, 16)]
    prefix = np.zeros(10, dtype=_U64)
    for negative in (0, 1):
        sign = b"-" if negative else b""
        prefix[5 * negative] = _word(sign)
        for zeros in range(4):
            prefix[5 * negative + 1 + zeros] = _word(sign + b"0." + b"0" * zeros)
    width = 2 * _E_OFFSET + 1
    suffix = np.zeros(2 * width, dtype=_U64)
    for last, sep in ((0, b","), (1, b"\n")):
        suffix[width * last] = _word(sep)
        for d in range(-330, 331):
            if not -4 <= d < 17:
                suffix[width * last + d + _E_OFFSET] = _word(b"e%+03d" % d + sep)
    return _Tables(digits4, trailing4.astype(np.int64), tuple(low), tuple(point), prefix, suffix)


def _split(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = _SPLITTER * a
    high = c - (c - a)
    return high, a - high


def _digits_integer(a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, F, ambiguous) for S = a * 10^(16 - d): N = round(S) and F = floor(S) as int64,
    and where the rounding is not certain (S within TIE_MARGIN of a half)."""
    hi_table, lo_table = _powers_of_ten()
    index = 16 - _P_MIN - d
    p_hi, p_lo = hi_table[index], lo_table[index]
    h = a * p_hi
    a_hi, a_lo = _split(a)
    b_hi, b_lo = _split(p_hi)
    low = ((a_hi * b_hi - h) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    whole = np.floor(h)
    rest = (h - whole) + (low + a * p_lo)
    below = np.floor(rest)
    fraction = rest - below
    floor = whole.astype(np.int64) + below.astype(np.int64)
    return floor + (fraction > 0.5), floor, np.abs(fraction - 0.5) < TIE_MARGIN


def _decimal(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, d, decided) for magnitudes ``a`` (N = 0, d = 0 for zeros): the 17 significant
    digits as an integer, the decimal exponent of the rounded value (the one ``%g`` uses)
    and where both are exact.

    ``d`` is right when ``10^16 <= floor(a * 10^(16 - d)) < 10^17``; ``log10`` may miss
    by one near a power of ten, so those values are redone with ``d -+ 1``. A rounding
    that carries into an 18th digit (N = 10^17) is N = 10^16 with ``d + 1``.
    """
    zero = a == 0.0
    decided = zero | ((a >= LOWEST) & (a <= HIGHEST))
    safe = np.where(decided & ~zero, a, 1.0)
    d = np.floor(np.log10(safe)).astype(np.int64)
    n, floor, ambiguous = _digits_integer(safe, d)
    for _ in range(2):
        low, high = floor < 10**16, floor >= 10**17
        wrong = np.flatnonzero(low | high)
        if not wrong.size:
            break
        d[wrong] += np.where(low[wrong], -1, 1)
        n[wrong], floor[wrong], ambiguous[wrong] = _digits_integer(safe[wrong], d[wrong])
    decided &= ~ambiguous & (floor >= 10**16) & (floor < 10**17)
    carry = n == 10**17
    n[carry] = 10**16
    d[carry] += 1
    decided |= zero
    n[zero], d[zero] = 0, 0
    return n, d, decided


def _slots(values: np.ndarray, last_column: np.ndarray) -> np.ndarray:
    """(m, 5) uint64: each value's text and separator in 40 bytes, unused bytes zero.

    Word 0: sign and the ``0.000`` of fixed notation below 1; words 1-3: the digits that
    are shown, with the point inserted after the integer part (the digits after it moved
    up one byte); word 4: the exponent and the separator.
    """
    tables = _tables()
    a = np.abs(values)
    finite = np.isfinite(a)
    n, d, decided = _decimal(np.where(finite, a, 0.0))
    decided &= finite
    # The digits D0..D16 of N in four-digit groups: g0..g3 = D0..D15, u = D16.
    q = n // 10**9
    r = n % 10**9
    u = r % 10
    r //= 10
    g0, g1, g2, g3 = q // 10**4, q % 10**4, r // 10**4, r % 10**4
    digits4, trailing4 = tables.digits4, tables.trailing4
    thirty_two, eight, fifty_six = _U64(32), _U64(8), _U64(56)
    a0 = digits4[g0] | (digits4[g1] << thirty_two)
    a1 = digits4[g2] | (digits4[g3] << thirty_two)
    a2 = u.astype(_U64) + _U64(ord("0"))
    # Trailing zero digits (17 for zero, whose one digit is shown anyway).
    zeros = (u == 0) * (
        1
        + trailing4[g3]
        + (g3 == 0) * (trailing4[g2] + (g2 == 0) * (trailing4[g1] + (g1 == 0) * trailing4[g0]))
    )
    last = np.maximum(16 - zeros, 0)  # the last non-zero digit
    fixed = (d >= -4) & (d < 17)
    small = fixed & (d < 0)
    int_end = (fixed & ~small) * d  # digits up to here are always shown
    keep = np.maximum(last, int_end) + 1
    has_point = ~small & (last > int_end)
    split = 18 - has_point * (17 - int_end)  # the point's byte; 18: no point
    low, point = tables.low, tables.point
    a0 &= low[0][keep]
    a1 &= low[1][keep]
    a2 &= low[2][keep]
    b0 = a0 << eight
    b1 = (a1 << eight) | (a0 >> fifty_six)
    b2 = (a2 << eight) | (a1 >> fifty_six)
    after = split + 1
    words = np.empty((values.shape[0], 5), dtype=_U64)
    words[:, 1] = (a0 & low[0][split]) | (b0 & ~low[0][after]) | point[0][split]
    words[:, 2] = (a1 & low[1][split]) | (b1 & ~low[1][after]) | point[1][split]
    words[:, 3] = (a2 & low[2][split]) | (b2 & ~low[2][after]) | point[2][split]
    words[:, 0] = tables.prefix[5 * np.signbit(values) - small * d]
    words[:, 4] = tables.suffix[(2 * _E_OFFSET + 1) * last_column + ~fixed * (d + _E_OFFSET)]
    for i in np.flatnonzero(~decided):
        text = (b"%.17g" % values[i]) + (b"\n" if last_column[i] else b",")
        words[i] = np.frombuffer(text.ljust(_SLOT, b"\0"), dtype=_U64)
    return words


def _text(values: np.ndarray) -> bytes:
    """The ``%.17g`` rows of a (m, k) chunk."""
    m, k = values.shape
    last_column = np.zeros((m, k), dtype=np.intp)
    last_column[:, -1] = 1
    words = _slots(values.reshape(-1), last_column.reshape(-1))
    flat = words.view(np.uint8).reshape(-1)
    return flat[flat != 0].tobytes()


def format_rows(table: np.ndarray, chunk_rows: int = CHUNK_ROWS, prefix: bytes = b"") -> bytes:
    """``table`` (n, k) float64 as text: each row its values at ``%.17g`` joined by ``,``,
    ended by a newline; byte for byte ``"".join(",".join("%.17g" % v for v in row) + "\\n"
    for row in table)``, after ``prefix`` (a header: joined once, no extra copy).
    """
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError("format_rows takes a 2-D array")
    if table.shape[0] == 0 or table.shape[1] == 0:
        return prefix + b"\n" * table.shape[0]
    parts = [prefix]
    for begin in range(0, table.shape[0], chunk_rows):
        parts.append(_text(table[begin : begin + chunk_rows]))
    return b"".join(parts)
