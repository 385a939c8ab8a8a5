"""trajectory.csv's number formatting in C: the same bytes as Python's ``"%.12g" % x`` (and ``"%d"`` for the
status column), ~10x faster than formatting each value in Python.

Python formats a float with David Gay's correctly rounded dtoa; this formatter computes the 12 significant
digits exactly too: for ``1e-8 <= |x| < 1e12`` the double ``m 2^k`` is multiplied by ``10^(11 - e)`` in 128-bit
integers and rounded half to even (as dtoa and glibc do on exact ties); outside that range, and for subnormal
numbers, it calls ``snprintf("%.12g")``, which glibc also rounds correctly. NaN of either sign is written
``nan`` and the infinities ``inf`` / ``-inf`` as Python does (glibc would write ``-nan``). Byte-identity with
Python's formatting is tested on random and edge values (tests/test_simulate_csv_format.py).

The C is compiled once into the per-user compile cache (:func:`ukgen.codegen.runtime.compile_shared`: keyed by
content, owner and mode checked, atomic rename). Without a C compiler, or when the cache is unusable,
:func:`formatter` returns ``None`` and :func:`ukgen.sim.report.write_csv` formats in Python (same bytes).
"""
from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

import numpy as np

from ukgen.core.errors import UkgenError

C_SOURCE = r"""
/* ukgen: "%.12g" formatting of double rows for trajectory.csv (see ukgen/sim/csv_format.py). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static const uint64_t POW10[20] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL, 100000000ULL,
    1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL, 10000000000000ULL,
    100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL, 100000000000000000ULL,
    1000000000000000000ULL, 10000000000000000000ULL};

static const char DIGITS2[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* x > 0 finite normal: the 12 significant digits (M, 1e11 <= M < 1e12) and the decimal exponent X of
   x rounded to 12 digits, exactly; 0 if x is outside the exact range. */
static int digits12(double x, uint64_t *M, int *X) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    int be = (int)((bits >> 52) & 0x7ff);
    if (be == 0 || be == 0x7ff) return 0;
    uint64_t m = (bits & ((1ULL << 52) - 1)) | (1ULL << 52);
    int k = be - 1075; /* x = m 2^k */
    int e = ((be - 1023) * 78913) >> 18; /* floor(log10(2^(be - 1023))): e or e - 1 for x (fixed below) */
    for (int attempt = 0; attempt < 3; attempt++) {
        int p = 11 - e;
        if (p < 0 || p > 19 || k >= 0) return 0;
        unsigned __int128 N = (unsigned __int128)m * POW10[p]; /* x 10^p = N 2^k exactly */
        int sh = -k;
        if (sh >= 127) return 0;
        unsigned __int128 q = N >> sh;
        unsigned __int128 rem = N - (q << sh);
        unsigned __int128 half = (unsigned __int128)1 << (sh - 1);
        if (q >= (unsigned __int128)POW10[12]) { e++; continue; } /* log10 was low */
        if (q < (unsigned __int128)POW10[11]) { e--; continue; }  /* log10 was high */
        if (rem > half || (rem == half && (q & 1))) q++;          /* round half to even */
        if (q == (unsigned __int128)POW10[12]) { q = POW10[11]; e++; }
        *M = (uint64_t)q;
        *X = e;
        return 1;
    }
    return 0;
}

static int fmt_g12(double x, char *o) {
    char *s = o;
    if (isnan(x)) { memcpy(s, "nan", 3); return 3; }
    if (signbit(x)) { *s++ = '-'; x = -x; }
    if (isinf(x)) { memcpy(s, "inf", 3); return (int)(s - o) + 3; }
    if (x == 0.0) { *s++ = '0'; return (int)(s - o); }
    uint64_t M;
    int X;
    if (!digits12(x, &M, &X)) return (int)(s - o) + snprintf(s, 32, "%.12g", x);
    char d[12];
    uint32_t hi = (uint32_t)(M / 1000000u), lo = (uint32_t)(M % 1000000u);
    for (int i = 2; i >= 0; i--) {
        memcpy(d + 2 * i, DIGITS2 + 2 * (hi % 100u), 2); hi /= 100u;
        memcpy(d + 6 + 2 * i, DIGITS2 + 2 * (lo % 100u), 2); lo /= 100u;
    }
    int nd = 12;
    while (nd > 1 && d[nd - 1] == '0') nd--; /* %g drops trailing zeros */
    if (X >= -4 && X < 12) {
        if (X >= 0) {
            memcpy(s, d, (size_t)(X + 1)); s += X + 1;
            if (nd > X + 1) { *s++ = '.'; memcpy(s, d + X + 1, (size_t)(nd - X - 1)); s += nd - X - 1; }
        } else {
            *s++ = '0'; *s++ = '.';
            for (int i = 0; i < -X - 1; i++) *s++ = '0';
            memcpy(s, d, (size_t)nd); s += nd;
        }
    } else {
        *s++ = d[0];
        if (nd > 1) { *s++ = '.'; memcpy(s, d + 1, (size_t)(nd - 1)); s += nd - 1; }
        *s++ = 'e';
        *s++ = X < 0 ? '-' : '+';
        int a = X < 0 ? -X : X;
        if (a >= 100) { *s++ = (char)('0' + a / 100); a %= 100; *s++ = (char)('0' + a / 10); *s++ = (char)('0' + a % 10); }
        else { *s++ = (char)('0' + a / 10); *s++ = (char)('0' + a % 10); }
    }
    return (int)(s - o);
}

/* One value (for tests). */
int ukgen_csv_g12(double x, char *out) { return fmt_g12(x, out); }

/* rows x cols doubles (row-major) as CSV lines, the column int_col (-1: none) written "%lld" from ints[row]
   instead; returns the bytes written, or -1 if they would not fit in cap (28 per value is always enough). */
long long ukgen_csv_rows(const double *data, long long rows, long long cols, long long int_col,
                         const long long *ints, char *out, long long cap) {
    char *s = out;
    char *end = out + cap;
    for (long long r = 0; r < rows; r++) {
        if (end - s < 28 * (cols + 1)) return -1;
        const double *row = data + r * cols;
        for (long long c = 0; c < cols; c++) {
            if (c) *s++ = ',';
            if (c == int_col) s += snprintf(s, 24, "%lld", ints[r]);
            else s += fmt_g12(row[c], s);
        }
        *s++ = '\n';
    }
    return (long long)(s - out);
}
"""

_UNSET = object()
_lib = _UNSET


def _load():
    from ukgen.codegen.runtime import compile_shared, load_shared

    with tempfile.TemporaryDirectory(prefix="ukgen-csv-") as tmp:
        src = Path(tmp) / "ukgen_csv_format.c"
        src.write_text(C_SOURCE, encoding="utf-8")
        lib = load_shared(compile_shared(src))
    dptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    iptr = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
    lib.ukgen_csv_rows.argtypes = [dptr, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong, iptr,
                                   ctypes.c_char_p, ctypes.c_longlong]
    lib.ukgen_csv_rows.restype = ctypes.c_longlong
    lib.ukgen_csv_g12.argtypes = [ctypes.c_double, ctypes.c_char_p]
    lib.ukgen_csv_g12.restype = ctypes.c_int
    return lib


def formatter():
    """The compiled formatter library (compiled on first use, then from the cache), or ``None`` when there
    is no C compiler or the compile cache cannot be used (the caller formats in Python)."""
    global _lib
    if _lib is _UNSET:
        try:
            _lib = _load()
        except (UkgenError, OSError):
            _lib = None
    return _lib


def format_g12(lib, x: float) -> str:
    """One value as the C formatter writes it (for tests)."""
    buf = ctypes.create_string_buffer(40)
    n = lib.ukgen_csv_g12(float(x), buf)
    return buf.raw[:n].decode("ascii")


class RowFormatter:
    """Formats blocks of rows into one reused buffer (``rows`` x ``cols`` at most per call)."""

    def __init__(self, lib, rows: int, cols: int) -> None:
        self.lib, self.cols = lib, cols
        self.cap = 28 * (cols + 1) * max(rows, 1) + 1
        self.buf = ctypes.create_string_buffer(self.cap)

    def __call__(self, block: np.ndarray, int_col: int, ints: np.ndarray) -> bytes:
        """The CSV lines of ``block`` (rows x cols doubles), column ``int_col`` from ``ints`` as integers."""
        block = np.ascontiguousarray(block, dtype=np.float64)
        rows, cols = block.shape
        if cols != self.cols or 28 * (cols + 1) * rows + 1 > self.cap:
            raise UkgenError("internal error: CSV block larger than the formatter's buffer")
        ints = np.ascontiguousarray(ints, dtype=np.int64).reshape(rows)
        n = self.lib.ukgen_csv_rows(block, rows, cols, int_col, ints, self.buf, self.cap)
        if n < 0:  # cannot happen (28 bytes per value is more than any value takes)
            raise UkgenError("internal error: CSV buffer too small")
        return ctypes.string_at(self.buf, n)


def format_rows(lib, block: np.ndarray, int_col: int, ints: np.ndarray) -> str:
    """The CSV lines of ``block`` (rows x cols doubles), column ``int_col`` from ``ints`` as integers."""
    block = np.asarray(block)
    return RowFormatter(lib, *block.shape)(block, int_col, ints).decode("ascii")
