"""A lambdified SymPy matrix evaluated with NumPy array operations across its entries, bit-identical to the
lambdified function.

``sympy.lambdify(args, Matrix, "numpy", cse=True)`` evaluates every entry with NumPy *scalar* operations
(``numpy.array([[e1], [e2], ...])`` of ``numpy.float64`` values): at 64 robots the true plant's ``F`` costs
~80 us per call, most of it Python overhead per entry. :func:`vectorize_lambdified` reads the function's own
source (the code lambdify generated, never spec text), keeps its common subexpressions as they are, groups
the entries that have the same expression shape (operators, functions, integer constants and operand
types; variables and float constants may differ), and evaluates each group once on gathered arrays.

Only operations whose array result equals the scalar one bit for bit are applied to arrays: ``+ - * /``,
unary minus, and the ufuncs in :data:`VECTOR_UFUNCS` (checked element by element against their scalar
results, see tests/test_simulate_vector_plant.py). Everything else (``**``, which NumPy computes differently
for arrays and scalars, and any other function) is applied element by element to the same scalar types the
lambdified function would see (``numpy.float64`` for state values, Python ``float`` for ``t`` as the RK4
loop passes it). A source form it does not recognise gives ``None``: the caller keeps the scalar function.
"""
from __future__ import annotations

import ast
import inspect
import itertools
import operator
from collections.abc import Callable

import numpy as np

#: ufuncs whose result on an array equals, element by element, their result on each scalar
VECTOR_UFUNCS = frozenset({"sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
                           "exp", "expm1", "log", "log1p", "sqrt", "absolute", "abs", "sign"})
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_PYOPS = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv, "**": operator.pow}
_UNOPS = {ast.USub: "-", ast.UAdd: "+"}


class _Unsupported(Exception):
    pass


def _kind_of_binop(op: str, kl: str, kr: str) -> str:
    """The scalar type of ``l op r``: 'n' numpy.float64, 'p' Python float, 'i' Python int."""
    if "n" in (kl, kr):
        return "n"
    if kl == kr == "i":
        if op in "+-*":
            return "i"
        raise _Unsupported("int ** int or int / int outside a constant")  # the type depends on the values
    return "p"


def _to_scalar(kind: str):
    return {"n": np.float64, "p": float}[kind]


def _ew_binop(op: str, a, b, ka: str, kb: str, va: bool, vb: bool) -> np.ndarray:
    """``a op b`` element by element with the lambdified function's scalar types (``va`` / ``vb``: the
    operand is an array of per-entry values, else one shared scalar object)."""
    fn = _PYOPS[op]
    size = len(a) if va else len(b)
    xs = map(_to_scalar(ka), a) if va else itertools.repeat(a, size)
    ys = map(_to_scalar(kb), b) if vb else itertools.repeat(b, size)
    return np.array([fn(x, y) for x, y in zip(xs, ys)], dtype=float)


def _ew_call(f, kinds: tuple[str, ...], vec: tuple[bool, ...], *args) -> np.ndarray:
    size = next(len(a) for a, v in zip(args, vec) if v)
    cols = [map(_to_scalar(k), a) if v else itertools.repeat(a, size) for a, k, v in zip(args, kinds, vec)]
    return np.array([f(*xs) for xs in zip(*cols)], dtype=float)


class _Compiler:
    def __init__(self, fn: Callable, nstate: int) -> None:
        self.glb = fn.__globals__
        src = inspect.getsource(fn)
        tree = ast.parse(src)
        if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef):
            raise _Unsupported("not one function")
        fdef = tree.body[0]
        a = fdef.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.defaults or getattr(a, "posonlyargs", []):
            raise _Unsupported("arguments")
        self.params = [x.arg for x in a.args]
        if len(self.params) != 1 + nstate:
            raise _Unsupported("argument count")
        # t: a Python float (the RK4 loop's k * dt); q, qd: numpy.float64 (unpacked from float64 arrays)
        self.kind = {self.params[0]: "p", **{p: "n" for p in self.params[1:]}}
        if len(set(self.params)) != len(self.params) or any(p.startswith("_") for p in self.params):
            raise _Unsupported("argument names")  # the generated code's own names start with _
        self.index = {p: i for i, p in enumerate(self.params[1:])}  # position in z = [q, qd]
        *assigns, ret = fdef.body
        for st in assigns:
            if not (isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name)):
                raise _Unsupported("statement")
            name = st.targets[0].id
            if name in self.kind or name.startswith("_"):
                raise _Unsupported("reassigned name")
            self.kind[name] = self._kind(st.value)
        if not (isinstance(ret, ast.Return) and isinstance(ret.value, ast.Call) and not ret.value.keywords
                and isinstance(ret.value.func, ast.Name) and self.glb.get(ret.value.func.id) is np.array
                and len(ret.value.args) == 1 and isinstance(ret.value.args[0], ast.List)):
            raise _Unsupported("return form")
        rows = ret.value.args[0].elts
        if not rows or not all(isinstance(r, ast.List) for r in rows) or len({len(r.elts) for r in rows}) != 1:
            raise _Unsupported("not a matrix")
        self.shape = (len(rows), len(rows[0].elts))
        self.entries = [e for r in rows for e in r.elts]
        self.assigns = assigns

    # -- static analysis --------------------------------------------------------------------------
    def _func(self, node: ast.expr):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords):
            raise _Unsupported("call form")
        f = self.glb.get(node.func.id)
        if not isinstance(f, np.ufunc):
            raise _Unsupported(f"function {node.func.id}")
        return f

    def _kind(self, node: ast.expr) -> str:
        if isinstance(node, ast.Constant) and type(node.value) in (int, float):
            return "i" if type(node.value) is int else "p"
        if isinstance(node, ast.Name):
            if node.id not in self.kind:
                raise _Unsupported(f"name {node.id}")
            return self.kind[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            if self._const(node):  # a folded number such as (1/5): Python computes it, as in the function
                return "i" if type(self._const_value(node)) is int else "p"
            return _kind_of_binop(_BINOPS[type(node.op)], self._kind(node.left), self._kind(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            return self._kind(node.operand)
        if isinstance(node, ast.Call):
            self._func(node)
            for x in node.args:
                self._kind(x)
            return "n"
        raise _Unsupported(type(node).__name__)

    def _const(self, node: ast.expr) -> bool:
        return all(isinstance(x, ast.Constant) or isinstance(x, (ast.BinOp, ast.UnaryOp, ast.operator, ast.unaryop))
                   for x in ast.walk(node))

    def _const_value(self, node: ast.expr):
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.UnaryOp):
            v = self._const_value(node.operand)
            return -v if isinstance(node.op, ast.USub) else +v
        return _PYOPS[_BINOPS[type(node.op)]](self._const_value(node.left), self._const_value(node.right))

    def signature(self, node: ast.expr) -> tuple:
        """The shape of an entry: what must agree for entries to be evaluated together."""
        if self._const(node):
            v = self._const_value(node)
            if type(v) not in (int, float):
                raise _Unsupported("constant")
            return ("I", v) if type(v) is int else ("F",)
        if isinstance(node, ast.Name):
            return ("N", self._kind(node))
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return ("B", _BINOPS[type(node.op)], self.signature(node.left), self.signature(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            return ("U", _UNOPS[type(node.op)], self.signature(node.operand))
        if isinstance(node, ast.Call):
            self._func(node)
            return ("C", node.func.id, tuple(self.signature(x) for x in node.args))
        raise _Unsupported(type(node).__name__)

    # -- code generation ----------------------------------------------------------------------------
    def group_code(self, nodes: list[ast.expr], consts: dict[str, object], lines: list[str]) -> tuple[str, str, bool]:
        """Code for the same-shaped ``nodes`` (one per entry of a group): (expression, scalar kind, whether
        it is an array of per-entry values)."""
        head = nodes[0]
        if self._const(head):
            vals = [self._const_value(x) for x in nodes]
            kind = "i" if type(vals[0]) is int else "p"
            if all(v == vals[0] and repr(v) == repr(vals[0]) for v in vals):  # one shared value (-0.0 kept)
                return f"({vals[0]!r})", kind, False
            name = f"_c{len(consts)}"
            consts[name] = np.array(vals, dtype=float)
            return name, kind, True
        if isinstance(head, ast.Name):
            names = [x.id for x in nodes]
            kind = self.kind[head.id]
            if all(n == names[0] for n in names):
                self.used.add(names[0])
                return names[0], kind, False
            if all(n in self.index for n in names):
                name = f"_c{len(consts)}"
                consts[name] = np.array([self.index[n] for n in names], dtype=np.intp)
                return f"_z[{name}]", kind, True
            self.used.update(names)
            return f"_array([{', '.join(names)}], dtype=float)", kind, True
        if isinstance(head, ast.UnaryOp):
            code, kind, vec = self.group_code([x.operand for x in nodes], consts, lines)
            return f"({_UNOPS[type(head.op)]}{code})", kind, vec
        if isinstance(head, ast.BinOp):
            op = _BINOPS[type(head.op)]
            lc, lk, lv = self.group_code([x.left for x in nodes], consts, lines)
            rc, rk, rv = self.group_code([x.right for x in nodes], consts, lines)
            kind = _kind_of_binop(op, lk, rk)
            if op != "**" or not (lv or rv):  # exact on arrays (or all shared scalars: the function's own op)
                return f"({lc} {op} {rc})", kind, lv or rv
            return f"_ew_binop({op!r}, {lc}, {rc}, {lk!r}, {rk!r}, {lv}, {rv})", kind, True
        if isinstance(head, ast.Call):
            parts = [self.group_code([x.args[i] for x in nodes], consts, lines) for i in range(len(head.args))]
            vec = any(p[2] for p in parts)
            fname = head.func.id
            if fname in VECTOR_UFUNCS or not vec:
                return f"{fname}({', '.join(p[0] for p in parts)})", "n", vec
            kinds = tuple(p[1] for p in parts)
            vecs = tuple(p[2] for p in parts)
            return f"_ew_call({fname}, {kinds!r}, {vecs!r}, {', '.join(p[0] for p in parts)})", "n", True
        raise _Unsupported(type(head).__name__)

    def build(self) -> Callable:
        groups: dict[tuple, list[int]] = {}
        for i, e in enumerate(self.entries):
            groups.setdefault(self.signature(e), []).append(i)
        consts: dict[str, object] = {}
        body = [f"    {ast.unparse(st)}" for st in self.assigns]
        self.used = {x.id for st in self.assigns for x in ast.walk(st.value) if isinstance(x, ast.Name)}
        for members in groups.values():
            code, _kind, _vec = self.group_code([self.entries[i] for i in members], consts, body)
            name = f"_c{len(consts)}"
            consts[name] = np.array(members, dtype=np.intp)
            body.append(f"    _out[{name}] = {code}")
        # the state values the code reads as scalars (numpy.float64, as when unpacked into the function)
        unpack = [f"    {p} = _z[{i}]" for p, i in self.index.items() if p in self.used]
        src = "\n".join([
            "def _vectorized(_t, _q, _qd):",
            "    _z = _concatenate((_q, _qd))",
            f"    {self.params[0]} = _t",
            *unpack,
            f"    _out = _empty({self.shape[0] * self.shape[1]})",
            *body,
            "    return _out",
        ])
        glb = dict(self.glb)  # the lambdified function's namespace (numpy's functions), plus the helpers
        glb.update(consts, _ew_binop=_ew_binop, _ew_call=_ew_call, _array=np.array, _empty=np.empty,
                   _concatenate=np.concatenate)
        code = compile(src, "<ukgen.sim.vector_eval>", "exec")
        exec(code, glb)  # noqa: S102 -- the lambdified function's own code, regrouped (no spec text)
        fn = glb["_vectorized"]
        fn.source = src
        return fn


def vectorize_lambdified(fn: Callable, nstate: int) -> Callable | None:
    """``g(t, q, qd)`` -> the entries of ``fn(t, *q, *qd)`` flattened (row-major) as a float64 array, bit for
    bit, for ``fn`` made by ``sympy.lambdify([t, *q, *qd], Matrix, "numpy", cse=True)`` (``nstate`` = 2 n)
    and ``t`` a Python float; ``None`` if the function's source is not of the form this module reads."""
    try:
        return _Compiler(fn, nstate).build()
    except (_Unsupported, OSError, TypeError, SyntaxError, ValueError, ArithmeticError):
        return None
