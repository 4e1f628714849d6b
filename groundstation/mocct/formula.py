"""Goal formulas (CONTRACTS.md grammar): parse to a small typed AST, evaluate, translate to z3.

Grammar (lowest precedence first)::

    formula := ('forall' | 'exists') VAR (',' VAR)* '.' formula | iff
    iff     := imp ('<->' imp)*
    imp     := or ('->' imp)?                      # right associative
    or      := and ('|' and)*
    and     := unary ('&' unary)*
    unary   := '!' unary | quantified | cmp
    cmp     := sum (('=' | '!=' | '<' | '<=' | '>' | '>=') sum)?
    sum     := primary (('+' | '-') primary)*
    primary := INT | 'true' | 'false' | '(' formula ')' | NUM '(' GOAL ')'
             | COUNT '(' VAR ':' formula ')' | AT '(' OBJ ',' GOAL ')' | LABEL '(' OBJ ')' | OBJ

OBJ is a bound variable or an object id; `=`/`!=` also compare objects.  Objects live at goal
sites or at their own start site; the semantics are evaluated over an assignment object -> goal
index (or -1 for "still at its own start site").
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Union

import z3

from groundstation.errors import BadInput

START = -1  # location value meaning "at its own start site"


# ------------------------------------------------------------------------------------------------ AST
@dataclass(frozen=True)
class Const:
    value: int | bool


@dataclass(frozen=True)
class Var:
    name: str  # bound variable or object id (resolved at check time)


@dataclass(frozen=True)
class Label:
    label: str
    obj: Var


@dataclass(frozen=True)
class At:
    obj: Var
    goal: str


@dataclass(frozen=True)
class Num:
    goal: str


@dataclass(frozen=True)
class Count:
    var: str
    body: Node


@dataclass(frozen=True)
class Not:
    arg: Node


@dataclass(frozen=True)
class BinOp:
    op: str  # & | -> <-> + - = != < <= > >=
    left: Node
    right: Node


@dataclass(frozen=True)
class Quant:
    kind: str  # forall | exists
    var: str
    body: Node


Node = Union[Const, Var, Label, At, Num, Count, Not, BinOp, Quant]

_TOKEN = re.compile(r"\s*(?:(<->|->|<=|>=|!=|[!&|()+\-=<>,.:])|(\d+)|([A-Za-z_][A-Za-z0-9_]*))")
_CMP = ("=", "!=", "<", "<=", ">", ">=")
_KEYWORDS = {"forall", "exists", "true", "false", "NUM", "COUNT", "AT"}


def _where(text: str, pos: int) -> str:
    near = text[pos:pos + 12] or "end of formula"
    return f"formula {text!r} at column {pos + 1} (near {near!r})"


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.toks: list[tuple[str, str, int]] = []  # (kind, value, position)
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = _TOKEN.match(text, pos)
            if not m:
                p = pos + (len(text[pos:]) - len(text[pos:].lstrip()))
                raise BadInput(f"{_where(text, p)}: unexpected character {text[p]!r}")
            kind = "op" if m.group(1) else "int" if m.group(2) else "id"
            start = m.start(m.lastindex)
            self.toks.append((kind, m.group(m.lastindex), start))
            pos = m.end()
        self.i = 0

    def peek(self) -> tuple[str, str, int]:
        return self.toks[self.i] if self.i < len(self.toks) else ("end", "", len(self.text))

    def fail(self, msg: str, tok=None):
        tok = tok or self.peek()
        raise BadInput(f"{_where(self.text, tok[2])}: {msg}")

    def take(self, value: str | None = None, kind: str | None = None) -> tuple[str, str, int]:
        tok = self.peek()
        if (value is not None and tok[1] != value) or (kind is not None and tok[0] != kind) or tok[0] == "end":
            want = repr(value) if value else {"id": "a name", "int": "a number"}.get(kind or "", "more input")
            self.fail(f"expected {want}, found {tok[1]!r}" if tok[0] != "end" else f"expected {want}, formula ended")
        self.i += 1
        return tok

    def accept(self, value: str) -> bool:
        if self.peek()[1] == value and self.peek()[0] != "end":
            self.i += 1
            return True
        return False

    # grammar
    def parse(self) -> Node:
        if not self.toks:
            raise BadInput("formula is empty; write e.g. \"forall o. AT(o, g1)\"")
        node = self.formula()
        if self.peek()[0] != "end":
            self.fail(f"unexpected {self.peek()[1]!r} after a complete formula (missing operator?)")
        return node

    def formula(self) -> Node:
        if self.peek()[1] in ("forall", "exists"):
            return self.quant()
        return self.iff()

    def quant(self) -> Node:
        kind = self.take()[1]
        names = [self.var_name()]
        while self.accept(","):
            names.append(self.var_name())
        self.take(".")
        body = self.formula()
        for name in reversed(names):
            body = Quant(kind, name, body)
        return body

    def var_name(self) -> str:
        tok = self.take(kind="id")
        if tok[1] in _KEYWORDS:
            self.fail(f"{tok[1]!r} is a keyword, not a variable name", tok)
        return tok[1]

    def iff(self) -> Node:
        node = self.imp()
        while self.accept("<->"):
            node = BinOp("<->", node, self.imp())
        return node

    def imp(self) -> Node:
        node = self.or_()
        if self.accept("->"):
            return BinOp("->", node, self.imp())
        return node

    def or_(self) -> Node:
        node = self.and_()
        while self.accept("|"):
            node = BinOp("|", node, self.and_())
        return node

    def and_(self) -> Node:
        node = self.unary()
        while self.accept("&"):
            node = BinOp("&", node, self.unary())
        return node

    def unary(self) -> Node:
        if self.accept("!"):
            return Not(self.unary())
        if self.peek()[1] in ("forall", "exists"):
            return self.quant()
        node = self.sum_()
        if self.peek()[1] in _CMP and self.peek()[0] == "op":
            op = self.take()[1]
            node = BinOp(op, node, self.sum_())
        return node

    def sum_(self) -> Node:
        node = self.primary()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            op = self.take()[1]
            node = BinOp(op, node, self.primary())
        return node

    def primary(self) -> Node:
        kind, value, pos = self.peek()
        if kind == "int":
            self.i += 1
            return Const(int(value))
        if value == "(" and kind == "op":
            self.i += 1
            node = self.formula()
            self.take(")")
            return node
        if kind != "id":
            self.fail("expected an atom such as AT(o, g1), NUM(g1), COUNT(o: ...), a label or a number"
                      if kind != "end" else "formula ended where an atom was expected")
        self.i += 1
        if value in ("true", "false"):
            return Const(value == "true")
        if value == "NUM":
            self.take("(")
            goal = self.take(kind="id")[1]
            self.take(")")
            return Num(goal)
        if value == "COUNT":
            self.take("(")
            var = self.var_name()
            self.take(":")
            body = self.formula()
            self.take(")")
            return Count(var, body)
        if value == "AT":
            self.take("(")
            obj = Var(self.take(kind="id")[1])
            self.take(",")
            goal = self.take(kind="id")[1]
            self.take(")")
            return At(obj, goal)
        if value in ("forall", "exists"):
            self.fail("quantifier needs a variable and '.'")
        if self.accept("("):
            obj = Var(self.take(kind="id")[1])
            self.take(")")
            return Label(value, obj)
        return Var(value)


# ------------------------------------------------------------------------------------------ checking
@dataclass(frozen=True)
class Formula:
    """A parsed, checked goal formula over a fixed set of objects, labels and goals."""

    text: str
    root: Node
    objects: tuple[str, ...]
    goals: tuple[str, ...]
    labels: dict[str, frozenset[str]]  # object id -> its labels

    def holds(self, loc: dict[str, int]) -> bool:
        """Truth of the formula when object o is at goal index loc[o] (or START)."""
        return bool(_eval(self, self.root, {}, loc))

    def to_z3(self, locvars: dict[str, z3.ArithRef]) -> z3.BoolRef:
        return _z3(self, self.root, {}, locvars)


def parse_formula(text: str, objects: dict[str, tuple[str, ...]], goals: tuple[str, ...]) -> Formula:
    """Parse and type-check `text`; `objects` maps object id -> labels. Raises BadInput with the position."""
    root = _Parser(text).parse()
    known_labels = {lab for labs in objects.values() for lab in labs}
    f = Formula(text, root, tuple(objects), tuple(goals), {o: frozenset(labs) for o, labs in objects.items()})
    t = _type(f, root, frozenset(), known_labels)
    if t != "bool":
        raise BadInput(f"formula {text!r} is a number, not a condition; compare it, e.g. \"NUM(g1) = 4\"")
    return f


def _type(f: Formula, n: Node, bound: frozenset[str], labels: set[str]) -> str:
    def goal(g: str):
        if g not in f.goals:
            raise BadInput(f"formula {f.text!r}: unknown goal {g!r}; goals in the scenario: {', '.join(f.goals)}")

    def obj(v: Var):
        if v.name not in bound and v.name not in f.objects:
            raise BadInput(f"formula {f.text!r}: unknown variable or object {v.name!r}; bind it with "
                           f"'forall {v.name}.' or 'exists {v.name}.', or use an object id")

    if isinstance(n, Const):
        return "bool" if isinstance(n.value, bool) else "int"
    if isinstance(n, Var):
        obj(n)
        return "obj"
    if isinstance(n, Label):
        obj(n.obj)
        if n.label not in labels:
            raise BadInput(f"formula {f.text!r}: unknown label {n.label!r}; labels on objects: "
                           f"{', '.join(sorted(labels)) or 'none (add labels = [...] to [[objects]])'}")
        return "bool"
    if isinstance(n, At):
        obj(n.obj)
        goal(n.goal)
        return "bool"
    if isinstance(n, Num):
        goal(n.goal)
        return "int"
    if isinstance(n, Count):
        if _type(f, n.body, bound | {n.var}, labels) != "bool":
            raise BadInput(f"formula {f.text!r}: COUNT({n.var}: ...) needs a condition inside")
        return "int"
    if isinstance(n, Quant):
        if _type(f, n.body, bound | {n.var}, labels) != "bool":
            raise BadInput(f"formula {f.text!r}: the body of '{n.kind} {n.var}.' must be a condition")
        return "bool"
    if isinstance(n, Not):
        if _type(f, n.arg, bound, labels) != "bool":
            raise BadInput(f"formula {f.text!r}: '!' applies to a condition, not a number or object")
        return "bool"
    assert isinstance(n, BinOp)
    lt, rt = _type(f, n.left, bound, labels), _type(f, n.right, bound, labels)
    if n.op in ("&", "|", "->", "<->"):
        if lt != "bool" or rt != "bool":
            raise BadInput(f"formula {f.text!r}: '{n.op}' joins conditions; got {lt} and {rt}")
        return "bool"
    if n.op in ("+", "-"):
        if lt != "int" or rt != "int":
            raise BadInput(f"formula {f.text!r}: '{n.op}' adds numbers; got {lt} and {rt}")
        return "int"
    if lt == rt == "obj" and n.op in ("=", "!="):
        return "bool"
    if lt != "int" or rt != "int":
        raise BadInput(f"formula {f.text!r}: '{n.op}' compares numbers (or objects with = and !=); "
                       f"got {lt} and {rt}")
    return "bool"


def _resolve(v: Var, env: dict[str, str]) -> str:
    return env.get(v.name, v.name)


_PY_CMP = {
    "=": lambda a, b: a == b, "!=": lambda a, b: a != b, "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b, ">": lambda a, b: a > b, ">=": lambda a, b: a >= b,
}


def _eval(f: Formula, n: Node, env: dict[str, str], loc: dict[str, int]):
    if isinstance(n, Const):
        return n.value
    if isinstance(n, Var):
        return _resolve(n, env)
    if isinstance(n, Label):
        return n.label in f.labels[_resolve(n.obj, env)]
    if isinstance(n, At):
        return loc[_resolve(n.obj, env)] == f.goals.index(n.goal)
    if isinstance(n, Num):
        g = f.goals.index(n.goal)
        return sum(1 for o in f.objects if loc[o] == g)
    if isinstance(n, Count):
        return sum(1 for o in f.objects if _eval(f, n.body, {**env, n.var: o}, loc))
    if isinstance(n, Quant):
        vals = (_eval(f, n.body, {**env, n.var: o}, loc) for o in f.objects)
        return all(vals) if n.kind == "forall" else any(vals)
    if isinstance(n, Not):
        return not _eval(f, n.arg, env, loc)
    a = _eval(f, n.left, env, loc)
    if n.op == "&":
        return a and _eval(f, n.right, env, loc)
    if n.op == "|":
        return a or _eval(f, n.right, env, loc)
    if n.op == "->":
        return (not a) or _eval(f, n.right, env, loc)
    b = _eval(f, n.right, env, loc)
    if n.op == "<->":
        return a == b
    if n.op == "+":
        return a + b
    if n.op == "-":
        return a - b
    return _PY_CMP[n.op](a, b)


def _z3(f: Formula, n: Node, env: dict[str, str], lv: dict[str, z3.ArithRef]):
    if isinstance(n, Const):
        return z3.BoolVal(n.value) if isinstance(n.value, bool) else z3.IntVal(n.value)
    if isinstance(n, Var):
        return _resolve(n, env)  # object ids are compared syntactically (ground quantifiers)
    if isinstance(n, Label):
        return z3.BoolVal(n.label in f.labels[_resolve(n.obj, env)])
    if isinstance(n, At):
        return lv[_resolve(n.obj, env)] == f.goals.index(n.goal)
    if isinstance(n, Num):
        g = f.goals.index(n.goal)
        return z3.Sum([z3.If(lv[o] == g, 1, 0) for o in f.objects]) if f.objects else z3.IntVal(0)
    if isinstance(n, Count):
        terms = [z3.If(_z3(f, n.body, {**env, n.var: o}, lv), 1, 0) for o in f.objects]
        return z3.Sum(terms) if terms else z3.IntVal(0)
    if isinstance(n, Quant):
        parts = [_z3(f, n.body, {**env, n.var: o}, lv) for o in f.objects]
        return (z3.And(parts) if n.kind == "forall" else z3.Or(parts)) if parts else z3.BoolVal(n.kind == "forall")
    if isinstance(n, Not):
        return z3.Not(_z3(f, n.arg, env, lv))
    a, b = _z3(f, n.left, env, lv), _z3(f, n.right, env, lv)
    if isinstance(a, str):  # object (in)equality
        same = a == b
        return z3.BoolVal(same if n.op == "=" else not same)
    ops = {
        "&": lambda: z3.And(a, b), "|": lambda: z3.Or(a, b), "->": lambda: z3.Implies(a, b),
        "<->": lambda: a == b, "+": lambda: a + b, "-": lambda: a - b, "=": lambda: a == b,
        "!=": lambda: a != b, "<": lambda: a < b, "<=": lambda: a <= b, ">": lambda: a > b,
        ">=": lambda: a >= b,
    }
    return ops[n.op]()
