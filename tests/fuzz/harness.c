/*
 * libFuzzer harness for the C that ukgen generates (any spec, double or float).
 *
 * Built by tests/fuzz/driver.py:
 *   clang -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
 *         -DFUZZ_NAME=<name> -DFUZZ_UPPER=<NAME> -DFUZZ_HEADER='"<name>.h"' [-DFUZZ_FLOAT]
 *         -DFUZZ_STATUS_BITS=<or of the header's NAME_STATUS_* values>
 *         -DFUZZ_TOLS=<the header's NAME_*_TOL and NAME_DAMPING values>
 *         -I <folder> harness.c <folder>/<name>.c -lm
 *
 * Input: one 9-byte record per value, in the order t, dt, q[NQ], qd[NQ], alpha_hat[NALPHA], then
 * every field of NAME_params (spec parameters, kappa, lambda, k1, k2). Record = selector byte + 8
 * payload bytes; missing bytes read as 0 (selector 0: the nominal value). Selector % 8:
 *   0 nominal (default params / default alpha; 0 for t, q, qd; 1e-3 for dt)
 *   1, 2 raw: the first sizeof(real) payload bytes are the value's bits (any NaN, Inf, denormal)
 *   3 a value from the dictionary below (payload[0] picks it, payload[1] & 1 flips the sign)
 *   4 nominal * (1 + k 2^-e), k = (int8) payload[0], e = payload[1] % 64 (just beside the nominal)
 *   5 nominal * 2^s, s = (int8) payload[0] (huge and tiny values of the right shape)
 *   6 -nominal (negative zero for a zero nominal)
 *   7 raw value, then n ulps away, n = (int8) selector / 8 (-16 .. 15)
 *
 * Invariants (abort, so libFuzzer keeps the input, on any violation), from docs/CONTRACT.md and the
 * README's status table:
 *   - no sanitizer report (ASan: every array is heap-allocated at its exact size; UBSan);
 *   - every output of NAME_constraints, NAME_control and NAME_step is finite (outputs are
 *     pre-filled with NaN, so an output never written fails too);
 *   - the status uses only the documented bits 1..32;
 *   - when a zeroing bit (4, 8, 16, 32) is set, every output of that function is exactly zero;
 *   - a NaN/Inf in t, q, qd, alpha_hat (control, step), dt (step) or a parameter (constraints,
 *     NAME_check_params) sets NONFINITE_INPUT; NAME_check_params returns 0 for finite parameters;
 *   - NAME_step rejects (a zeroing bit) a dt that is not finite or not positive; with a zeroing bit it
 *     leaves alpha_hat unchanged, without one alpha_hat is finite and equals
 *     alpha_hat + dt * alpha_hat_dot of NAME_control, and tau, beta and the status equal NAME_control's;
 *   - the const inputs are not modified.
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include FUZZ_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define FN(x) CAT(FUZZ_NAME, x)
#define K(x) CAT(FUZZ_UPPER, x)

typedef FN(_real) real;
typedef FN(_params) params;

#define NQ K(_NQ)
#define NC K(_NC)
#define NALPHA K(_NALPHA)
#define NPARAMS K(_NPARAMS)
#define ZEROING (K(_STATUS_MASS_NOT_PD) | K(_STATUS_NONFINITE_INPUT) | K(_STATUS_OUTSIDE_DOMAIN) \
                 | K(_STATUS_NONFINITE_OUTPUT))
#define DOCUMENTED (FUZZ_STATUS_BITS) /* every NAME_STATUS_* of the header (the driver reads them) */
#define NVALUES (2 + 2 * NQ + NALPHA + NPARAMS)
#define RECORD 9

#ifdef FUZZ_FLOAT
#define R_MAX FLT_MAX
#define R_MIN FLT_MIN
#define R_EPS FLT_EPSILON
#define R_MANT FLT_MANT_DIG
#define R_LDEXP ldexpf
#define R_NEXT nextafterf
#define R_SQRT sqrtf
#else
#define R_MAX DBL_MAX
#define R_MIN DBL_MIN
#define R_EPS DBL_EPSILON
#define R_MANT DBL_MANT_DIG
#define R_LDEXP ldexp
#define R_NEXT nextafter
#define R_SQRT sqrt
#endif

/* The params struct holds NPARAMS reals and nothing else: it is filled from an array by memcpy. */
typedef char params_layout_check[(sizeof(params) == NPARAMS * sizeof(real)) ? 1 : -1];

/* Interesting values: non-finite, extremes of the type, denormals, the rank tolerances and their
 * neighbours, powers of ten across the range, angles. Filled once (some need the math library). */
static const double tols[] = {FUZZ_TOLS};
#define NDICT (38 + 3 * (int)(sizeof tols / sizeof tols[0]))
static real dict[NDICT];
static int dict_ready;

static void fill_dict(void)
{
    int i = 0;
    size_t k;
    dict[i++] = 0;
    dict[i++] = 1;
    dict[i++] = 2;
    dict[i++] = (real)0.5;
    dict[i++] = (real)NAN;
    dict[i++] = (real)INFINITY;
    dict[i++] = R_MAX;
    dict[i++] = R_NEXT(R_MAX, 0);
    dict[i++] = R_SQRT(R_MAX);
    dict[i++] = 1 / R_SQRT(R_MAX);
    dict[i++] = R_MIN;                         /* smallest normal */
    dict[i++] = R_MIN / 2;                     /* denormal */
    dict[i++] = R_NEXT(0, 1);                  /* smallest denormal */
    dict[i++] = R_NEXT(R_MIN, 0);              /* largest denormal */
    dict[i++] = R_EPS;
    dict[i++] = 1 + R_EPS;
    dict[i++] = 1 - R_EPS / 2;
    for (k = 0; k < sizeof tols / sizeof tols[0]; ++k) {
        dict[i++] = (real)tols[k];
        dict[i++] = R_NEXT((real)tols[k], 0);
        dict[i++] = R_NEXT((real)tols[k], 1);
    }
#ifdef FUZZ_FLOAT
    dict[i++] = (real)1e-44;                   /* denormal in float */
#else
    dict[i++] = (real)1e-300;
#endif
    dict[i++] = (real)1e-30;
    dict[i++] = (real)1e-15;
    dict[i++] = (real)1e-8;
    dict[i++] = (real)1e-3;
    dict[i++] = (real)1e3;
    dict[i++] = (real)1e8;
    dict[i++] = (real)1e15;
    dict[i++] = (real)1e30;
#ifdef FUZZ_FLOAT
    dict[i++] = (real)1e38;
#else
    dict[i++] = (real)1e300;
#endif
    dict[i++] = R_LDEXP(1, R_MANT);            /* 2^53 (2^24 in float): integers stop being exact */
    dict[i++] = R_LDEXP(1, R_MANT) + 1;
    dict[i++] = (real)3.14159265358979323846;
    dict[i++] = (real)1.57079632679489661923;
    dict[i++] = (real)6.28318530717958647692;
    dict[i++] = (real)1e22;                    /* sin/cos of huge arguments */
    dict[i++] = (real)0.1;
    dict[i++] = (real)0.3;
    dict[i++] = (real)0.8;
    dict[i++] = (real)9.81;
    dict[i++] = (real)2500;
    dict_ready = (i == NDICT);
    if (!dict_ready) {
        fprintf(stderr, "harness: dictionary has %d entries, expected %d\n", i, NDICT);
        abort();
    }
}

static real decode(const uint8_t *rec, real nominal)
{
    const uint8_t *pl = rec + 1;
    real raw;
    memcpy(&raw, pl, sizeof raw);
    switch (rec[0] % 8) {
    case 0:
        return nominal;
    case 1:
    case 2:
        return raw;
    case 3: {
        real v = dict[pl[0] % NDICT];
        return (pl[1] & 1) ? -v : v;
    }
    case 4:
        return nominal * (1 + (real)(int8_t)pl[0] * R_LDEXP(1, -(int)(pl[1] % 64)));
    case 5:
        return R_LDEXP(nominal, (int8_t)pl[0]);
    case 6:
        return -nominal;
    default: {
        int n = (int8_t)rec[0] / 8, k;
        for (k = 0; k < (n < 0 ? -n : n); ++k) {
            raw = R_NEXT(raw, n < 0 ? -(real)INFINITY : (real)INFINITY);
        }
        return raw;
    }
    }
}

/* Decoded input of one run, printed when an invariant fails. */
static real V[NVALUES];

/* Union of the status bits each function returned, and whether 0 was returned, over the whole run:
 * printed at exit when UKGEN_FUZZ_REPORT is set, so the driver can check that the run reached every
 * branch of the contract (not only one path). */
static unsigned seen[3], seen_zero[3];

static void report(void)
{
    fprintf(stderr, "ukgen-fuzz statuses: constraints=%u/%u control=%u/%u step=%u/%u\n", seen[0], seen_zero[0],
            seen[1], seen_zero[1], seen[2], seen_zero[2]);
}

static void record(int which, int st)
{
    seen[which] |= (unsigned)st;
    seen_zero[which] |= (st == 0);
}

static void fail(const char *function, const char *what, int status)
{
    int i;
    fprintf(stderr, "\nINVARIANT VIOLATED in %s: %s (status %d)\ninputs (t, dt, q, qd, alpha_hat, params):\n",
            function, what, status);
    for (i = 0; i < NVALUES; ++i) {
        fprintf(stderr, "  [%d] %.17g (%a)\n", i, (double)V[i], (double)V[i]);
    }
    abort();
}

static int all_finite(const real *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static int all_zero(const real *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (x[i] != 0) {
            return 0;
        }
    }
    return 1;
}

static real *copy_of(const real *x, int n)
{
    real *c = malloc(sizeof(real) * (size_t)n);
    if (c == NULL) {
        abort();
    }
    memcpy(c, x, sizeof(real) * (size_t)n);
    return c;
}

static real *nan_array(int n)
{
    real *c = malloc(sizeof(real) * (size_t)n);
    int i;
    if (c == NULL) {
        abort();
    }
    for (i = 0; i < n; ++i) {
        c[i] = (real)NAN;
    }
    return c;
}

static void check_status(const char *function, int st)
{
    if (st & ~DOCUMENTED) {
        fail(function, "undocumented status bit", st);
    }
}

/* Outputs of one function: finite, and exactly zero with a zeroing bit. */
static void check_outputs(const char *function, int st, const real *a, int na, const real *b, int nb,
                          const real *c, int nc)
{
    check_status(function, st);
    if (!all_finite(a, na) || !all_finite(b, nb) || (c != NULL && !all_finite(c, nc))) {
        fail(function, "an output is not finite", st);
    }
    if ((st & ZEROING) && !(all_zero(a, na) && all_zero(b, nb) && (c == NULL || all_zero(c, nc)))) {
        fail(function, "a zeroing status bit is set but an output is not zero", st);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t rec[RECORD];
    real nominal[NVALUES];
    params p, p_copy;
    real *q, *qd, *alpha, *pv;
    real *q0, *qd0, *alpha0;
    real *A, *b, *c, *tau, *beta, *ahd, *tau2, *beta2, *alpha2;
    real t, dt;
    int i, st_p, st_k, st_c, st_s, state_finite, params_finite, dt_ok;

    if (!dict_ready) {
        fill_dict();
        if (getenv("UKGEN_FUZZ_REPORT") != NULL) {
            atexit(report);
        }
    }
    /* nominal values: t = 0, dt = 1e-3, q = qd = 0, default alpha, default params */
    memset(nominal, 0, sizeof nominal);
    nominal[1] = (real)1e-3;
    FN(_default_alpha)(nominal + 2 + 2 * NQ);
    FN(_default_params)(&p);
    memcpy(nominal + 2 + 2 * NQ + NALPHA, &p, sizeof p);
    for (i = 0; i < NVALUES; ++i) {
        size_t off = (size_t)i * RECORD;
        size_t k;
        for (k = 0; k < RECORD; ++k) {
            rec[k] = (off + k < size) ? data[off + k] : 0;
        }
        V[i] = decode(rec, nominal[i]);
    }
    t = V[0];
    dt = V[1];
    q = copy_of(V + 2, NQ);
    qd = copy_of(V + 2 + NQ, NQ);
    alpha = copy_of(V + 2 + 2 * NQ, NALPHA);
    pv = V + 2 + 2 * NQ + NALPHA;
    memcpy(&p, pv, sizeof p);
    memcpy(&p_copy, &p, sizeof p);
    q0 = copy_of(q, NQ);
    qd0 = copy_of(qd, NQ);
    alpha0 = copy_of(alpha, NALPHA);
    state_finite = isfinite(t) && all_finite(q, NQ) && all_finite(qd, NQ);
    params_finite = all_finite(pv, NPARAMS);

    st_p = FN(_check_params)(&p);
    if (st_p != (params_finite ? 0 : K(_STATUS_NONFINITE_INPUT))) {
        fail("check_params", "status does not match the parameters' finiteness", st_p);
    }

    A = nan_array(NC * NQ);
    b = nan_array(NC);
    c = nan_array(NC);
    st_k = FN(_constraints)(t, q, qd, &p, A, b, c);
    record(0, st_k);
    check_outputs("constraints", st_k, A, NC * NQ, b, NC, c, NC);
    if (!(state_finite && params_finite) && !(st_k & K(_STATUS_NONFINITE_INPUT))) {
        fail("constraints", "non-finite input without NONFINITE_INPUT", st_k);
    }

    tau = nan_array(NQ);
    beta = nan_array(NC);
    ahd = nan_array(NALPHA);
    st_c = FN(_control)(t, q, qd, alpha, &p, tau, beta, ahd);
    record(1, st_c);
    check_outputs("control", st_c, tau, NQ, beta, NC, ahd, NALPHA);
    if (!(state_finite && all_finite(alpha, NALPHA)) && !(st_c & K(_STATUS_NONFINITE_INPUT))) {
        fail("control", "non-finite t, q, qd or alpha_hat without NONFINITE_INPUT", st_c);
    }

    tau2 = nan_array(NQ);
    beta2 = nan_array(NC);
    alpha2 = copy_of(alpha, NALPHA);
    st_s = FN(_step)(t, dt, q, qd, alpha2, &p, tau2, beta2);
    record(2, st_s);
    check_outputs("step", st_s, tau2, NQ, beta2, NC, NULL, 0);
    dt_ok = isfinite(dt) && dt > 0;
    if (!dt_ok && !(st_s & ZEROING)) {
        fail("step", "dt not finite or not positive, but no zeroing bit", st_s);
    }
    if (st_s & ZEROING) {
        if (memcmp(alpha2, alpha, sizeof(real) * NALPHA) != 0) {
            fail("step", "alpha_hat changed although a zeroing bit is set", st_s);
        }
        if (dt_ok && !(st_c & ZEROING)) {
            /* step may refuse only an update that would not be finite */
            int finite_update = 1;
            for (i = 0; i < NALPHA; ++i) {
                finite_update &= isfinite(alpha[i] + dt * ahd[i]) != 0;
            }
            if (finite_update) {
                fail("step", "zeroing bit set although control succeeded and the update is finite", st_s);
            }
        }
    } else {
        if (!all_finite(alpha2, NALPHA)) {
            fail("step", "alpha_hat became non-finite", st_s);
        }
        if (st_s != st_c || memcmp(tau2, tau, sizeof(real) * NQ) != 0
            || memcmp(beta2, beta, sizeof(real) * NC) != 0) {
            fail("step", "status, tau or beta differ from control's", st_s);
        }
        for (i = 0; i < NALPHA; ++i) {
            real expect = alpha[i] + dt * ahd[i];
            if (memcmp(&alpha2[i], &expect, sizeof expect) != 0) {
                fail("step", "alpha_hat is not alpha_hat + dt * alpha_hat_dot", st_s);
            }
        }
    }
    if ((st_c & ZEROING) && !(st_s & ZEROING)) {
        fail("step", "control set a zeroing bit but step did not", st_s);
    }

    if (memcmp(q, q0, sizeof(real) * NQ) != 0 || memcmp(qd, qd0, sizeof(real) * NQ) != 0
        || memcmp(alpha, alpha0, sizeof(real) * NALPHA) != 0 || memcmp(&p, &p_copy, sizeof p) != 0) {
        fail("constraints/control/step", "a const input was modified", 0);
    }

    free(q);
    free(qd);
    free(alpha);
    free(q0);
    free(qd0);
    free(alpha0);
    free(A);
    free(b);
    free(c);
    free(tau);
    free(beta);
    free(ahd);
    free(tau2);
    free(beta2);
    free(alpha2);
    return 0;
}
