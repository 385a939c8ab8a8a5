"""Identifiers the generated C and Python define, include or use, for the spec loader's name checks.

No project imports here (the spec loader imports this module). A spec's parameter, coordinate,
constraint and robot names never become bare identifiers in generated code (they are printed as
``p->m1``, ``p_m1``, ``q[0]``, or not at all), so only *macros* and keywords can break them:
a parameter named ``NAN`` or ``ZHU_YANG_2022_NQ`` is macro-expanded inside ``p->NAN``.
:func:`reserved_c_names` lists exactly those. :func:`generated_locals` lists the template's own
locals, for completeness and tests; they cannot collide with spec names and are not reserved.
"""
from __future__ import annotations

import keyword

C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline "
    "int long register restrict return short signed sizeof static struct switch typedef union unsigned "
    "void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn "
    "_Static_assert _Thread_local".split())

#: The header is also valid C++ (``extern "C"``): a struct member may not be a C++ keyword.
CXX_KEYWORDS = frozenset(
    "alignas alignof and and_eq asm bitand bitor bool catch char16_t char32_t char8_t class compl concept "
    "consteval constexpr constinit const_cast co_await co_return co_yield decltype delete dynamic_cast "
    "explicit export false friend mutable namespace new noexcept not not_eq nullptr operator or or_eq "
    "private protected public reinterpret_cast requires static_assert static_cast template this "
    "thread_local throw true try typeid typename using virtual wchar_t xor xor_eq".split())

#: Macros of <math.h> (C99, plus the POSIX/GNU constants glibc defines outside strict modes).
MATH_MACROS = frozenset(
    "HUGE_VAL HUGE_VALF HUGE_VALL INFINITY NAN FP_INFINITE FP_NAN FP_NORMAL FP_SUBNORMAL FP_ZERO "
    "FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0 FP_ILOGBNAN MATH_ERRNO MATH_ERREXCEPT "
    "math_errhandling fpclassify isfinite isinf isnan isnormal signbit isgreater isgreaterequal isless "
    "islessequal islessgreater isunordered issignaling iscanonical issubnormal iszero "
    "M_E M_LOG2E M_LOG10E M_LN2 M_LN10 M_PI M_PI_2 M_PI_4 M_1_PI M_2_PI M_2_SQRTPI M_SQRT2 M_SQRT1_2 "
    "M_El M_LOG2El M_LOG10El M_LN2l M_LN10l M_PIl M_PI_2l M_PI_4l M_1_PIl M_2_PIl M_2_SQRTPIl M_SQRT2l "
    "M_SQRT1_2l FP_INT_UPWARD FP_INT_DOWNWARD FP_INT_TOWARDZERO FP_INT_TONEARESTFROMZERO FP_INT_TONEAREST "
    "DOMAIN SING OVERFLOW UNDERFLOW TLOSS PLOSS HUGE X_TLOSS".split())

#: Macros of <float.h> (C99 and C11).
FLOAT_MACROS = frozenset(
    f"{p}_{s}" for p in ("FLT", "DBL", "LDBL")
    for s in ("DIG", "EPSILON", "MANT_DIG", "MAX", "MAX_10_EXP", "MAX_EXP", "MIN", "MIN_10_EXP", "MIN_EXP",
              "DECIMAL_DIG", "HAS_SUBNORM", "TRUE_MIN")
) | frozenset("FLT_RADIX FLT_ROUNDS FLT_EVAL_METHOD DECIMAL_DIG".split())

#: Macros of <stdint.h> (a reader's code may include it next to the header).
STDINT_MACROS = frozenset(
    [f"{u}INT{w}_{s}" for u in ("", "U") for w in (8, 16, 32, 64) for s in ("MAX", "C")]
    + [f"INT{w}_MIN" for w in (8, 16, 32, 64)]
    + [f"{u}INT_{kind}{w}_MAX" for u in ("", "U") for kind in ("LEAST", "FAST") for w in (8, 16, 32, 64)]
    + [f"INT_{kind}{w}_MIN" for kind in ("LEAST", "FAST") for w in (8, 16, 32, 64)]
    + "INTMAX_C INTMAX_MAX INTMAX_MIN UINTMAX_C UINTMAX_MAX INTPTR_MAX INTPTR_MIN UINTPTR_MAX PTRDIFF_MAX "
      "PTRDIFF_MIN SIG_ATOMIC_MAX SIG_ATOMIC_MIN SIZE_MAX WCHAR_MAX WCHAR_MIN WINT_MAX WINT_MIN".split())

#: Macros compilers predefine outside strict ISO modes (gcc/clang -std=gnu*: ``linux`` is 1).
PREDEFINED_MACROS = frozenset("linux unix i386 i486 i586 i686 sun sparc mips vax".split())

#: Macros and identifiers of the CasADi backend's C (``--backend casadi``).
CASADI_MACROS = frozenset(
    "casadi_real casadi_int casadi_f0 casadi_s0 casadi_s1 casadi_s2 casadi_s3 casadi_s4 casadi_sq "
    "casadi_fmin casadi_fmax casadi_sign casadi_copy casadi_clear casadi_fill casadi_dot casadi_norm_2 "
    "CASADI_PREFIX CASADI_NAMESPACE_CONCAT CASADI_SYMBOL_EXPORT CASADI_MAX_NUM_THREADS CODEGEN_PREFIX "
    "casadi_int_min casadi_to_int".split())

#: Suffixes of the macros each generated header and source define, after ``NAME_`` (upper case).
GENERATED_MACRO_SUFFIXES = (
    "H", "NQ", "NC", "NALPHA", "NPARAMS", "ZERO_TOL", "RANK_TOL", "FAST_RANK_TOL", "DAMPING", "COND_TOL",
    "LIKELY", "UNLIKELY", "ERRORS", "NGUARD", "WORK_SIZE", "CASADI_H", "CASADI_NQ", "CASADI_NC", "CASADI_NALPHA",
)


def status_flag_names() -> tuple[str, ...]:
    """``STATUS_*`` flag names (kept here so this module imports nothing of the project)."""
    return ("RANK_LOSS_AMA", "RANK_LOSS_AAT", "MASS_NOT_PD", "NONFINITE_INPUT", "OUTSIDE_DOMAIN",
            "NONFINITE_OUTPUT", "ILL_CONDITIONED")


def generated_macros(spec_name: str) -> frozenset[str]:
    """Every macro the generated C of spec ``spec_name`` defines (``ZHU_YANG_2022_NQ``, ...)."""
    up = spec_name.upper()
    names = {f"{up}_{s}" for s in GENERATED_MACRO_SUFFIXES}
    names |= {f"{up}_STATUS_{f}" for f in status_flag_names()} | {f"{up}_CASADI_STATUS_{f}" for f in status_flag_names()}
    return frozenset(names)


def reserved_c_names(spec_name: str) -> frozenset[str]:
    """Names a parameter, coordinate, constraint or robot name of spec ``spec_name`` must not take:
    C, C++ and Python keywords and every macro the generated C defines or includes (``NAN``,
    ``M_PI``, ``linux``, ``NAME_NQ``, ``NAME_ERRORS``, ``casadi_real``, ...)."""
    return (C_KEYWORDS | CXX_KEYWORDS | frozenset(keyword.kwlist)
            | MATH_MACROS | FLOAT_MACROS | STDINT_MACROS | PREDEFINED_MACROS | CASADI_MACROS
            | generated_macros(spec_name))


def reserved_name_reason(name: str, spec_name: str) -> str | None:
    """Why ``name`` may not be a parameter/coordinate/constraint/robot name, or None if it may."""
    for what, names in (("a C keyword", C_KEYWORDS), ("a C++ keyword (the header is C++-compatible)", CXX_KEYWORDS),
                        ("a Python keyword", frozenset(keyword.kwlist)),
                        ("a macro of <math.h>", MATH_MACROS), ("a macro of <float.h>", FLOAT_MACROS),
                        ("a macro of <stdint.h>", STDINT_MACROS), ("a macro C compilers predefine", PREDEFINED_MACROS),
                        ("a name in the CasADi backend's C", CASADI_MACROS),
                        ("a macro of the generated C", generated_macros(spec_name))):
        if name in names:
            return f"{name!r} is {what}"
    if name.upper().startswith(spec_name.upper() + "_"):
        return f"{name!r} starts with the spec name {spec_name!r} + '_', the prefix of the generated C's macros"
    if name.startswith("_") and (name[1:2] == "_" or name[1:2].isupper()):
        return f"{name!r} is reserved in C (a leading '__' or '_' and a capital)"
    return None


#: Standard C headers: a spec named ``math`` would generate ``math.h`` next to its ``#include <math.h>``.
C_HEADERS = frozenset(
    "assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal stdalign stdarg "
    "stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath threads time uchar wchar wctype "
    "casadi".split())


def reserved_spec_name_reason(spec_name: str) -> str | None:
    """Why ``spec_name`` may not name a spec (it prefixes every generated identifier and file)."""
    if spec_name.startswith("_"):
        return f"spec name {spec_name!r} starts with '_' (C reserves '__' and '_X' prefixes; '_' alone gives '__real')"
    if spec_name.lower() in C_HEADERS:
        return f"spec name {spec_name!r} would generate {spec_name}.h, the name of a standard C header"
    low = spec_name.lower()
    if low in C_KEYWORDS or low in CXX_KEYWORDS or keyword.iskeyword(spec_name):
        return f"spec name {spec_name!r} is a keyword"
    return None


#: The templates' own locals and helper names (C and NumPy). A spec name is never printed as a bare
#: identifier, so these are listed for tests and documentation, not reserved.
def generated_locals() -> frozenset[str]:
    """Locals of the generated functions (``tau``, ``beta``, ``gain``, ``nb``, ``phi``, ...)."""
    return frozenset(
        "t q qd p dt tau beta alpha_hat alpha_hat_dot status sum i j l n s d x v S L drop scale mu attempt "
        "flag ok sjj allow_damping check guard A b c mass Lm Z col dropm Sb L1 L2 drop1 drop2 rb nb nb2 "
        "inv_nb2 phi robust gain numpy math B single kappa lam k1 k2 pre post rhs fallback Lf dropf badf bad1 "
        "bad2 finite_in finite_out bad out values value entries params unknown".split())
