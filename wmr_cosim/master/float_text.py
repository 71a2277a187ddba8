"""Float64 values as the text ``repr`` gives them, a block at a time, vectorised with numpy.

The results CSV holds every value as ``repr`` writes it: the fewest significant digits that
read back to the same float64 and, among those, the nearest to it (David Gay's dtoa, mode 0),
so a result read back is bit-identical. ``repr`` costs about 1 us per value on a loaded
2-core machine, which made the CSV writer process the slowest part of a run that records 40
columns at 1 kHz. :func:`csv_lines` computes the same digits with exact integer arithmetic on
uint64 arrays (128-bit products in two words; the method of Ryu and of Steele & White: the
interval of decimals that round to the value, its shortest member, the nearest one of those)
and lays them out as ``repr`` does. Values it does not cover are formatted by ``repr``: nan,
inf, subnormals, magnitudes below about 1e-14 or at least 2**52, and exact ties between two
shortest candidates. The module needs only numpy: the CSV writer process loads it by path.
"""
from __future__ import annotations

import numpy as np

_U = np.uint64
#: the largest power of five used (5**31 < 2**72, so a significand times it stays below 2**125)
_S_MAX = 31
_P5 = [5 ** s for s in range(_S_MAX + 1)]
_P5_HI = np.array([p >> 64 for p in _P5], dtype=_U)
_P5_LO = np.array([p & (2 ** 64 - 1) for p in _P5], dtype=_U)
_POW10 = np.array([10 ** k for k in range(20)], dtype=_U)
_M32 = _U(0xFFFFFFFF)
#: values formatted at a time (:func:`csv_lines` splits larger blocks)
BLOCK_VALUES = 8192
# Every value is laid out in one template row of characters, from which a mask per layout picks
# the characters of its text in order: '-', the prefix "0.000" of 0.000ddd, the 17 significant
# digits (left-aligned, padded with zeros) each followed by a '.', 'e', the exponent's sign and
# three digits, the separator.
_MINUS, _PREFIX, _DIGIT0, _E, _SEP = 0, 1, 6, 40, 45
_WIDTH = _SEP + 1
_N_FIXED = 2 * 17 * 20   # layouts (sign, 1-17 digits, decimal exponent -4..15); then scientific


def _layouts() -> np.ndarray:
    """For each layout key, which template characters make up the text."""
    masks = np.zeros((_N_FIXED + 2 * 17 * 2, _WIDTH), dtype=bool)

    def digits(n):
        return [_DIGIT0 + 2 * i for i in range(n)]

    for neg in (0, 1):
        for p in range(1, 18):
            for e in range(-4, 16):
                if e >= 0:   # ddd.ddd: the digits, the '.' after the units digit, at least one decimal
                    cols = digits(max(p, e + 2)) + [_DIGIT0 + 2 * e + 1]
                else:        # 0.000ddd
                    cols = list(range(_PREFIX, _PREFIX + 1 - e)) + digits(p)
                masks[neg + 2 * (p - 1) + 34 * (e + 4), [_MINUS] * neg + cols + [_SEP]] = True
            for three in (0, 1):   # d.ddde-05, de+16, d.ddde-100
                cols = [_DIGIT0] + ([_DIGIT0 + 1] + digits(p)[1:] if p > 1 else [])
                cols += [_E, _E + 1] + [_E + 2 + i for i in range(1 - three, 3)]
                masks[_N_FIXED + neg + 2 * (p - 1) + 34 * three, [_MINUS] * neg + cols + [_SEP]] = True
    return masks


_LAYOUTS = _layouts()
_TEMPLATE = np.frombuffer(b"-0.000" + b"0." * 17 + b"e+000,", dtype=np.uint8)


def _shr(hi, lo, k):
    """The low 64 bits of the 128-bit (hi, lo) shifted right by k (0 <= k < 128), and whether
    any bit shifted out was set. numpy shifts by 64 or more give 0."""
    small = k < 64
    q = np.where(small, (lo >> k) | (hi << (_U(64) - k)), hi >> (k - _U(64)))
    one = _U(1)
    rest = np.where(small, (lo & ((one << k) - one)) != 0,
                    (lo != 0) | ((hi & ((one << (k - _U(64))) - one)) != 0))
    return q, rest


def _digits(a: np.ndarray, bits: np.ndarray):
    """The shortest round-trip digits of positive normal values ``a``: (digits as an integer,
    decimal exponent of the first digit, ok); where ok is False the values need ``repr``."""
    be = ((bits >> _U(52)) & _U(0x7FF)).astype(np.int64)
    frac = bits & _U((1 << 52) - 1)
    m = frac | _U(1 << 52)
    # floor(log10(2**(be - 1023))) (Ryu's integer form): the value's decimal exponent or one less
    e_est = ((be - 1023) * 78913) >> 18
    s = 16 - e_est                   # scale: V = a * 10**s has 17 or 18 digits, V < 2**63
    f = -(be - 1075 + s)             # V = m * 5**s / 2**f
    ok = (s >= 0) & (s <= _S_MAX) & (f >= 0) & (be > 1)
    sc = s.clip(0, _S_MAX)
    sh = (f + 2).clip(2, 127).astype(_U)
    p_hi, p_lo = _P5_HI[sc], _P5_LO[sc]
    # t = m * 5**s in 128 bits, in 32-bit halves (m < 2**53, 5**s < 2**72)
    m0, m1, p0, p1 = m & _M32, m >> _U(32), p_lo & _M32, p_lo >> _U(32)
    t00, t01, t10 = m0 * p0, m0 * p1, m1 * p0
    mid = (t00 >> _U(32)) + (t01 & _M32) + (t10 & _M32)
    lo = (t00 & _M32) | (mid << _U(32))
    hi = m1 * p1 + (t01 >> _U(32)) + (t10 >> _U(32)) + (mid >> _U(32)) + m * p_hi
    # c = 4 t: V * 2**sh; the interval of decimals that read back to a is c - wl .. c + wu over
    # 2**sh (half an ulp each side: 2 * 5**s; below a power of two the gap is half: 5**s)
    hi, lo = (hi << _U(2)) | (lo >> _U(62)), lo << _U(2)
    w_hi, w_lo = (p_hi << _U(1)) | (p_lo >> _U(63)), p_lo << _U(1)
    below_pow2 = frac == 0
    l_hi, l_lo = np.where(below_pow2, p_hi, w_hi), np.where(below_pow2, p_lo, w_lo)
    a_lo = lo - l_lo
    a_hi = hi - l_hi - (lo < l_lo).astype(_U)
    b_lo = lo + w_lo
    b_hi = hi + w_hi + (b_lo < lo).astype(_U)
    odd = (m & _U(1)).astype(bool)   # round-half-even reads a boundary back to a only if m is even
    aq, a_rest = _shr(a_hi, a_lo, sh)
    bq, b_rest = _shr(b_hi, b_lo, sh)
    low = aq + (a_rest | odd).astype(_U)
    high = bq - (~b_rest & odd).astype(_U)
    w2, below = _shr(hi, lo, sh - _U(1))            # floor(2 V)
    v_int, half_bit = w2 >> _U(1), (w2 & _U(1)).astype(bool)
    ok &= high >= low
    high = np.where(ok, high, low)
    # the most trailing zeros a member of [low, high] can have: at least floor(log10(n))
    k = np.searchsorted(_POW10, high - low + _U(1), side="right") - 1
    idx = np.flatnonzero(ok)
    while len(idx):
        kk = k[idx] + 1
        p = _POW10[kk]
        more = (high[idx] // p) * p >= low[idx]
        idx = idx[more]
        k[idx] = kk[more]
    p = _POW10[k]
    q_lo, q_hi = (low + p - _U(1)) // p, high // p
    qv = v_int // p
    r = v_int - qv * p
    half = p >> _U(1)                                 # 5 * 10**(k - 1); 0 for k = 0
    at_half = np.where(k == 0, half_bit, r == half)
    rest = np.where(k == 0, below, half_bit | below)  # the fraction beyond the compared part
    up = np.where(k == 0, half_bit & below, (r > half) | (at_half & rest))
    ok &= ~(at_half & ~rest)                          # exactly half-way: repr decides
    d = np.clip(qv + up.astype(_U), q_lo, q_hi)
    n_digits = np.searchsorted(_POW10, d, side="right")
    return d, n_digits, n_digits - 1 + k - s, ok


def csv_lines(values: np.ndarray) -> bytes:
    """The rows of a 2-D float64 array as CSV lines: each value as ``repr`` writes it,
    comma separated, a newline after each row (``",".join(map(repr, row)) + "\\n"``)."""
    values = np.asarray(values, dtype=np.float64)
    n_rows, n_cols = values.shape
    # arrays of a few thousand values stay in the cache: about 2x faster than whole blocks
    rows = max(1, BLOCK_VALUES // max(n_cols, 1))
    if n_rows > rows:
        return b"".join(_lines(values[i:i + rows]) for i in range(0, n_rows, rows))
    return _lines(values)


def _lines(values: np.ndarray) -> bytes:
    values = np.ascontiguousarray(values)
    n_rows, n_cols = values.shape
    x = values.ravel()
    if not len(x):
        return b""
    bits = x.view(_U)
    mag = bits & _U((1 << 63) - 1)
    zero = mag == 0
    neg = (bits >> _U(63)).astype(np.intp)
    with np.errstate(all="ignore"):
        a = np.abs(x)
        d, n_digits, e10, ok = _digits(np.where(zero, 1.0, a), np.where(zero, _U(1 << 62), mag))
    d = np.where(zero, _U(0), d)
    n_digits = np.where(zero, 1, n_digits).astype(np.intp)
    e10 = np.where(zero, 0, e10)
    ok |= zero
    grid = np.empty((len(x), _WIDTH), dtype=np.uint8)
    grid[:] = _TEMPLATE
    grid[:, _DIGIT0:_DIGIT0 + 34:2] = _digit_chars(d, n_digits)
    ae = np.abs(e10)
    grid[:, _E + 1] = np.where(e10 < 0, ord("-"), ord("+"))
    grid[:, _E + 2], grid[:, _E + 3], grid[:, _E + 4] = 48 + ae // 100, 48 + ae // 10 % 10, 48 + ae % 10
    sep = np.full(n_cols, ord(","), dtype=np.uint8)
    sep[-1] = ord("\n")
    grid.reshape(n_rows, n_cols, _WIDTH)[:, :, _SEP] = sep
    fixed = (e10 >= -4) & (e10 <= 15)
    key = np.where(fixed, neg + 2 * (n_digits - 1) + 34 * (e10 + 4),
                   _N_FIXED + neg + 2 * (n_digits - 1) + 34 * (ae >= 100))
    mask = np.take(_LAYOUTS, np.where(ok, key, 0), axis=0)
    for i in np.flatnonzero(~ok).tolist():   # the values the fast path does not cover
        text = repr(float(x[i])).encode() + bytes([grid[i, _SEP]])
        grid[i, :len(text)] = np.frombuffer(text, dtype=np.uint8)
        mask[i] = np.arange(_WIDTH) < len(text)
    return np.compress(mask.ravel(), grid.ravel()).tobytes()


def _digit_chars(d: np.ndarray, n_digits: np.ndarray) -> np.ndarray:
    """The digits of ``d`` as ASCII, left-aligned in 17 columns and padded with '0'."""
    g = np.empty((len(d), 17), dtype=np.uint8)
    left = d * _POW10[(17 - n_digits).clip(0, 19)]
    g[:, 0] = left // _U(10 ** 16)
    for group, first in ((left // _U(10 ** 8) % _U(10 ** 8), 1), (left % _U(10 ** 8), 9)):
        v = group.astype(np.uint32)
        for i in range(first + 7, first - 1, -1):
            g[:, i] = v % np.uint32(10)
            v //= np.uint32(10)
    g += 48
    return g
