"""Declarative joint rules: the checks of a model that relate several parameter values.

A single value is judged by its variable's :class:`~fmu_support.variables.Check`;
what depends on several values (``T_y`` a whole multiple of ``T_u``, a switch
that excludes another, a count bounded by a table's size) is a :class:`Rule`
of a model's ``RULES``. Like the checks, the rules are data: :func:`check_rules`
applies them in the Python build, and the native build generates the same
table into the model's ``config.h`` (``FMU_RULE_TABLE``), which the layer's
``fmu_check_rules`` (``fmu_support/native/fmu_util.c``) applies in the same
order with the same texts.

The vocabulary:

- operands are expressions of parameters (:func:`var`), constants and the
  operations ``+ - * /`` and :func:`round_` (half to even, C's ``nearbyint``),
  kept in postfix order so that C evaluates them with a small stack;
- a rule is one relation between two expressions (:func:`WholeMultiple`,
  :func:`Divides`, :func:`AtMost`, :func:`AtLeast`, :func:`LessThan`,
  :func:`GreaterThan`, :func:`Equal`), optionally applying only while a switch
  has a value (:class:`When`);
- its text is one template, ``%r`` (Python's ``repr`` of the value, C's
  ``fmu_repr``), ``%d`` (a whole number, ``%.0f``), ``%g`` (``%.6g``) and ``%%``,
  filled with the values of its ``args`` in order. Facts known when the rules
  are made (a built size) are written into the text and the expressions as
  constants.

Evaluation follows IEEE arithmetic as C does (a division by zero is an
infinity or NaN, not an exception), and a relation with a NaN operand fails.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional

from table_model.timegrid import whole_multiple

__all__ = ["Expr", "var", "const", "round_", "When", "Rule", "WholeMultiple", "Divides",
           "AtMost", "AtLeast", "LessThan", "GreaterThan", "Equal", "check_rules",
           "first_failing", "render", "RULE_KINDS", "OPERATIONS", "EXPR_MAX", "ARGS_MAX"]

#: The relations a rule can state, ``kind: meaning`` (the C layer's FmuRuleKind).
RULE_KINDS = {"whole_multiple": "a = k b for a whole k >= 0 (table_model.timegrid.whole_multiple)",
              "at_most": "a <= b", "less_than": "a < b", "equal": "a == b"}
#: The operations of an expression (postfix), with the operands each takes from the stack.
OPERATIONS = {"var": 0, "const": 0, "add": 2, "sub": 2, "mul": 2, "div": 2, "round": 1}
#: Most terms of one expression, and most arguments of one text (the C table's sizes).
EXPR_MAX = 12
ARGS_MAX = 4

_PLACEHOLDER = re.compile(r"%(.)", re.DOTALL)


def _div(a, b):
    """``a / b`` as IEEE arithmetic (and C) gives it, also for ``b = 0``."""
    if b != 0.0:
        return a / b
    if a == 0.0 or math.isnan(a):
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _round(x):
    """Round half to even (C's ``nearbyint``); an infinity or NaN stays as it is."""
    return float(round(x)) if math.isfinite(x) else x


_BINARY = {"add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
           "div": _div}


class Expr:
    """An expression of parameter values: a postfix tuple of terms.

    Each term is ``("var", name)``, ``("const", value)`` or an operation of
    :data:`OPERATIONS`. Built with :func:`var`, :func:`const`, :func:`round_`
    and ``+ - * /`` (numbers become constants).
    """

    __slots__ = ("terms",)

    def __init__(self, terms):
        self.terms = tuple(terms)

    def _op(self, other, op, swap=False):
        other = other if isinstance(other, Expr) else const(other)
        left, right = (other, self) if swap else (self, other)
        return Expr(left.terms + right.terms + ((op,),))

    def __add__(self, other):
        return self._op(other, "add")

    def __radd__(self, other):
        return self._op(other, "add", swap=True)

    def __sub__(self, other):
        return self._op(other, "sub")

    def __rsub__(self, other):
        return self._op(other, "sub", swap=True)

    def __mul__(self, other):
        return self._op(other, "mul")

    def __rmul__(self, other):
        return self._op(other, "mul", swap=True)

    def __truediv__(self, other):
        return self._op(other, "div")

    def __rtruediv__(self, other):
        return self._op(other, "div", swap=True)

    def names(self):
        """The parameter names the expression reads, in order of appearance."""
        return tuple(dict.fromkeys(t[1] for t in self.terms if t[0] == "var"))

    def __call__(self, values):
        """The value [the unit of the expression] from ``{name: value}``."""
        stack = []
        for term in self.terms:
            op = term[0]
            if op == "var":
                stack.append(float(values[term[1]]))
            elif op == "const":
                stack.append(float(term[1]))
            elif op == "round":
                stack.append(_round(stack.pop()))
            else:
                b, a = stack.pop(), stack.pop()
                stack.append(_BINARY[op](a, b))
        (value,) = stack
        return value

    def __repr__(self):
        return f"Expr({self.terms!r})"


def var(name):
    """The value of the parameter ``name``."""
    return Expr((("var", str(name)),))


def const(value):
    """A constant (a number known when the rules are made)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"a rule's constant must be finite, got {value!r}")
    return Expr((("const", value),))


def round_(expr):
    """``expr`` rounded half to even (a count: ``round_(var("T_y") / var("T_u"))``)."""
    expr = expr if isinstance(expr, Expr) else const(expr)
    return Expr(expr.terms + (("round",),))


@dataclass(frozen=True)
class When:
    """The switch a rule applies under: ``values[name] == value`` (``equal``) or ``!=``."""

    name: str
    value: float = 1.0
    equal: bool = True

    def __call__(self, values):
        return (float(values[self.name]) == float(self.value)) == self.equal


@dataclass(frozen=True)
class Rule:
    """One relation between two expressions of parameters, with its text.

    Attributes
    ----------
    name : str
        An identifier of the rule (tests and documents refer to it).
    kind : str
        A key of :data:`RULE_KINDS`: the relation ``a KIND b`` that must hold.
    a, b : Expr
        Its operands.
    text : str
        The refusal's text, a template (see the module docstring).
    args : tuple of Expr
        The values of the template's placeholders, in order.
    when : When or None
        The rule applies only while the switch holds; None: always.
    """

    name: str
    kind: str
    a: Expr
    b: Expr
    text: str
    args: tuple = ()
    when: Optional[When] = None

    def __post_init__(self):
        if not self.name.isidentifier():
            raise ValueError(f"rule name {self.name!r} is not an identifier")
        if self.kind not in RULE_KINDS:
            raise ValueError(f"rule {self.name}: unknown kind {self.kind!r}; known: "
                             f"{', '.join(RULE_KINDS)}")
        object.__setattr__(self, "args", tuple(self.args))
        placeholders = [m.group(1) for m in _PLACEHOLDER.finditer(self.text)]
        bad = [p for p in placeholders if p not in "rdg%"]
        if bad:
            raise ValueError(f"rule {self.name}: unknown placeholder %{bad[0]} (use %r, %d, %g "
                             f"or %%)")
        if sum(p != "%" for p in placeholders) != len(self.args) or len(self.args) > ARGS_MAX:
            raise ValueError(f"rule {self.name}: {len(self.args)} args for the placeholders of "
                             f"{self.text!r} (at most {ARGS_MAX})")
        for expr in (self.a, self.b, *self.args):
            if not isinstance(expr, Expr) or len(expr.terms) > EXPR_MAX:
                raise ValueError(f"rule {self.name}: an operand is not an Expr of at most "
                                 f"{EXPR_MAX} terms: {expr!r}")

    def names(self):
        """Every parameter the rule reads (its switch, operands and args)."""
        names = [] if self.when is None else [self.when.name]
        for expr in (self.a, self.b, *self.args):
            names += expr.names()
        return tuple(dict.fromkeys(names))

    def applies(self, values):
        """Whether the rule's switch holds (always without one)."""
        return self.when is None or self.when(values)

    def holds(self, values):
        """Whether ``a KIND b`` holds for the values (a NaN operand: it does not)."""
        a, b = self.a(values), self.b(values)
        if self.kind == "whole_multiple":
            return whole_multiple(a, b) is not None
        if self.kind == "at_most":
            return a <= b
        if self.kind == "less_than":
            return a < b
        return a == b

    def message(self, values):
        """The text with the values of ``args`` filled in."""
        return render(self.text, [arg(values) for arg in self.args])


def render(text, numbers):
    """Fill a rule's template with numbers, as the C layer does.

    ``%r``: ``repr`` of the float (C: ``fmu_repr``); ``%d``: a whole number,
    ``%.0f``; ``%g``: ``%.6g``; ``%%``: ``%``.
    """
    numbers = iter(numbers)

    def fill(match):
        kind = match.group(1)
        if kind == "%":
            return "%"
        x = float(next(numbers))
        return repr(x) if kind == "r" else format(x, ".0f" if kind == "d" else ".6g")
    return _PLACEHOLDER.sub(fill, text)


def _relation(kind, swap):
    def make(name, a, b, text, args=(), when=None):
        a = a if isinstance(a, Expr) else const(a)
        b = b if isinstance(b, Expr) else const(b)
        return Rule(name, kind, *((b, a) if swap else (a, b)), text, tuple(args), when)
    return make


#: ``a`` is a whole multiple ``k >= 0`` of ``b`` (the project's time-grid rule).
WholeMultiple = _relation("whole_multiple", False)
#: ``a`` divides ``b``: ``b`` is a whole multiple of ``a``.
Divides = _relation("whole_multiple", True)
#: ``a <= b``.
AtMost = _relation("at_most", False)
#: ``a >= b``.
AtLeast = _relation("at_most", True)
#: ``a < b``.
LessThan = _relation("less_than", False)
#: ``a > b``.
GreaterThan = _relation("less_than", True)
#: ``a == b``.
Equal = _relation("equal", False)


def first_failing(rules, values):
    """The first rule that applies and does not hold, or None."""
    for rule in rules:
        if rule.applies(values) and not rule.holds(values):
            return rule
    return None


def check_rules(rules, values):
    """Apply rules in order; raise ValueError with the first failing rule's text.

    Parameters
    ----------
    rules : sequence of Rule
    values : mapping
        ``{parameter name: value}``, each value already judged by its own
        check (the rules assume, e.g., a period > 0).

    Raises
    ------
    ValueError
        The text of the first rule that applies and does not hold.
    """
    rule = first_failing(rules, values)
    if rule is not None:
        raise ValueError(rule.message(values))
