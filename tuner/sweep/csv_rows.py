"""samples.csv's rows formatted by a compiled kernel: Python's ``%.10g`` and ``%d``, the same text, some 20 times faster.

Formatting 100,000 rows of twenty numbers with Python's ``%`` took 0.5 s, half of a whole 100,000-scenario
sweep's budget. Here a row is a fixed prefix (the file's label and axis) and cells of three kinds
(:data:`FLOAT` ``%.10g``, :data:`INT` ``%d``, :data:`EMPTY`), written into one byte buffer per chunk.

``%.10g`` of a finite ``x != 0``: the decimal exponent ``e`` of ``|x|`` and ``N = round(|x| 10^(9 - e))``, 10
digits, then fixed notation for ``-4 <= e < 10`` and exponent notation otherwise, trailing zeros dropped
(C99 7.21.6.1, which Python follows). ``|x| 10^(9 - e)`` is computed exactly as a sum of two doubles (Dekker's
product; ``10^k`` is exact in binary for ``0 <= k <= 22``), so the rounding is decided on the exact value; a
value whose product lies within 1e-6 of a half (where the tie rule would matter), or outside ``[1e-13, 1e10)``,
is formatted by Python itself (:func:`hard_cells`), so every cell is exactly Python's text. A test compares
them on seeded values, powers of ten, ties and the values a sweep writes.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["EMPTY", "FLOAT", "INT", "format_rows", "hard_cells"]

FLOAT, INT, EMPTY = 0, 1, 2
"""Cell kinds: ``%.10g``, ``%d`` (of an integral float), nothing."""

_POW10 = np.array([10.0**k for k in range(23)])  # exact in binary
_SPLIT = 134217729.0  # 2^27 + 1, Dekker's splitter
_CELL = 24  # bytes a fast-path cell takes at most (sign, 10 digits, point, up to 4 leading zeros / an exponent)


@numba.njit(cache=True)
def _two_prod(a: float, b: float) -> tuple[float, float]:
    """``a b = hi + lo`` exactly (Dekker; no FMA needed)."""
    hi = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    lo = ((ah * bh - hi) + ah * bl + al * bh) + al * bl
    return hi, lo


@numba.njit(cache=True)
def _digits(a: float, pow10: NDArray[np.float64]) -> tuple[int, int]:
    """``(N, e)``: ``|a|`` rounded to 10 significant digits ``N`` (10^9 <= N < 10^10) times ``10^(e - 9)``; ``N = -1`` where
    Python must decide (module docstring)."""
    if not (1e-13 <= a < 1e10):
        return -1, 0
    e = math.floor(math.log10(a))
    for _ in range(3):  # log10 may be off by one next to a power of ten: fix e on the exact product
        k = 9 - e
        if k < 0 or k > 22:
            return -1, 0
        hi, lo = _two_prod(a, pow10[k])
        if hi < 1e9 or (hi == 1e9 and lo < 0.0):
            e -= 1
        elif hi > 1e10 or (hi == 1e10 and lo >= 0.0):
            e += 1
        else:
            n = float(math.floor(hi))
            r = (hi - n) + lo
            if r < 0.0:
                n -= 1.0
                r += 1.0
            if abs(r - 0.5) < 1e-6:
                return -1, 0
            if r > 0.5:
                n += 1.0
            if n >= 1e10:
                return 1_000_000_000, e + 1
            return int(n), e
    return -1, 0


@numba.njit(cache=True)
def _put_int(v: int, out: NDArray[np.uint8], pos: int) -> int:
    if v < 0:
        out[pos] = 45  # '-'
        pos += 1
        v = -v
    start = pos
    while True:
        out[pos] = 48 + v % 10
        pos += 1
        v //= 10
        if v == 0:
            break
    i, j = start, pos - 1
    while i < j:
        out[i], out[j] = out[j], out[i]
        i += 1
        j -= 1
    return pos


@numba.njit(cache=True)
def _put_g10(x: float, out: NDArray[np.uint8], pos: int, pow10: NDArray[np.float64], d: NDArray[np.int64]) -> int:
    """``'%.10g' % x`` into ``out`` at ``pos`` (a value :func:`_digits` takes, or nan, inf, 0); returns the new end.
    ``d``: scratch for the 10 digits."""
    if x != x:
        out[pos], out[pos + 1], out[pos + 2] = 110, 97, 110  # nan
        return pos + 3
    if x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0):
        out[pos] = 45
        pos += 1
    a = abs(x)
    if a == math.inf:
        out[pos], out[pos + 1], out[pos + 2] = 105, 110, 102  # inf
        return pos + 3
    if a == 0.0:
        out[pos] = 48
        return pos + 1
    n, e = _digits(a, pow10)
    for i in range(9, -1, -1):
        d[i] = n % 10
        n //= 10
    last = 9
    while last > 0 and d[last] == 0:
        last -= 1
    if -4 <= e < 10:
        if e >= 0:
            for i in range(e + 1):
                out[pos] = 48 + d[i]
                pos += 1
            if last > e:
                out[pos] = 46  # '.'
                pos += 1
                for i in range(e + 1, last + 1):
                    out[pos] = 48 + d[i]
                    pos += 1
        else:
            out[pos], out[pos + 1] = 48, 46  # "0."
            pos += 2
            for _ in range(-e - 1):
                out[pos] = 48
                pos += 1
            for i in range(last + 1):
                out[pos] = 48 + d[i]
                pos += 1
        return pos
    out[pos] = 48 + d[0]
    pos += 1
    if last > 0:
        out[pos] = 46
        pos += 1
        for i in range(1, last + 1):
            out[pos] = 48 + d[i]
            pos += 1
    out[pos] = 101  # 'e'
    out[pos + 1] = 45 if e < 0 else 43
    pos += 2
    ae = -e if e < 0 else e
    if ae < 10:
        out[pos] = 48
        pos += 1
    return _put_int(ae, out, pos)


@numba.njit(cache=True)
def _hard(values: NDArray[np.float64], kinds: NDArray[np.int64], pow10: NDArray[np.float64]) -> NDArray[np.bool_]:
    out = np.zeros(values.shape, dtype=np.bool_)
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            x = values[i, j]
            if kinds[j] == FLOAT and x == x and x != 0.0 and abs(x) != math.inf:
                out[i, j] = _digits(abs(x), pow10)[0] < 0
    return out


def hard_cells(values: NDArray[np.float64], kinds: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Which ``%.10g`` cells of ``values`` (n, c) (kinds (c,)) the kernel leaves to Python (module docstring)."""
    return _hard(np.ascontiguousarray(values, dtype=np.float64), np.ascontiguousarray(kinds, dtype=np.int64), _POW10)


@numba.njit(cache=True)
def _rows(
    prefixes: NDArray[np.uint8], starts: NDArray[np.int64], tables: NDArray[np.float64], kinds: NDArray[np.int64],
    slots: NDArray[np.int64], extra: NDArray[np.uint8], pow10: NDArray[np.float64], out: NDArray[np.uint8],
) -> int:  # fmt: skip
    n_designs, n, cells = tables.shape
    pos = 0
    d = np.empty(10, dtype=np.int64)
    for i in range(n):
        for k in range(n_designs):
            for b in range(starts[k], starts[k + 1]):
                out[pos] = prefixes[b]
                pos += 1
            for j in range(cells):
                if j > 0:
                    out[pos] = 44  # ','
                    pos += 1
                kind = kinds[k, j]
                x = tables[k, i, j]
                s = slots[k, i, j]
                if s >= 0:
                    length = extra[s]
                    for b in range(length):
                        out[pos] = extra[s + 1 + b]
                        pos += 1
                elif kind == FLOAT:
                    pos = _put_g10(x, out, pos, pow10, d)
                elif kind == INT:
                    pos = _put_int(int(x), out, pos)
            out[pos] = 10  # '\n'
            pos += 1
    return pos


def format_rows(prefixes: list[bytes], tables: list[NDArray[np.float64]], kinds: list[NDArray[np.int64]]) -> bytes:
    """The rows of ``n`` scenarios, each design's row in turn per scenario: ``prefix`` then its cells (n, c) comma
    separated, as ``prefix + ",".join(cells) + "\\n"`` with Python's ``%.10g`` / ``%d`` (every design the same c)."""
    table = np.ascontiguousarray(np.stack(tables), dtype=np.float64)
    kind = np.ascontiguousarray(np.stack(kinds), dtype=np.int64)
    slots = np.full(table.shape, -1, dtype=np.int64)
    pieces: list[bytes] = []
    used = 0
    for k in range(table.shape[0]):
        for i, j in zip(*np.nonzero(hard_cells(table[k], kind[k])), strict=True):
            text = format(float(table[k, i, j]), ".10g").encode()  # the same as "%.10g" % x
            slots[k, i, j] = used
            pieces.append(bytes([len(text)]) + text)
            used += 1 + len(text)
    extra = np.frombuffer(b"".join(pieces) or b"\0", dtype=np.uint8)
    flat = np.frombuffer(b"".join(prefixes) or b"\0", dtype=np.uint8)
    starts = np.zeros(len(prefixes) + 1, dtype=np.int64)
    starts[1:] = np.cumsum([len(p) for p in prefixes])
    n_designs, n, cells = table.shape
    size = n * (int(starts[-1]) + n_designs * (cells * (_CELL + 1) + 1)) + used
    out = np.empty(max(size, 1), dtype=np.uint8)
    end = _rows(flat, starts, table, kind, slots, extra, _POW10, out)
    return out[:end].tobytes()
