"""Provides MathTree, voxcraft-sim's XML expression trees (StopConditionFormula, FitnessFunction)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from engine.errors import SceneError

_erf = np.frompyfunc(math.erf, 1, 1)


def _normal_cdf(a):
    return 0.5 * (1.0 + np.asarray(_erf(np.asarray(a, dtype=float) / math.sqrt(2.0)), dtype=float))


_UNARY: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "mtSQRT": np.sqrt,
    "mtSIN": np.sin,
    "mtCOS": np.cos,
    "mtTAN": np.tan,
    "mtATAN": np.arctan,
    "mtLOG": np.log,
    "mtINT": np.trunc,
    "mtABS": np.abs,
    "mtNOT": lambda a: np.where(a == 0, 1.0, 0.0),
    "mtNORMALCDF": _normal_cdf,
}

# For every binary node the result is `first child OP second child` (voxcraft's order).
_BINARY: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "mtADD": np.add,
    "mtSUB": np.subtract,
    "mtMUL": np.multiply,
    "mtDIV": np.divide,
    "mtPOW": np.power,
    "mtGREATERTHAN": lambda a, b: np.where(a > b, 1.0, 0.0),
    "mtLESSTHAN": lambda a, b: np.where(a < b, 1.0, 0.0),
    "mtAND": lambda a, b: np.where((a != 0) & (b != 0), 1.0, 0.0),
    "mtOR": lambda a, b: np.where((a != 0) | (b != 0), 1.0, 0.0),
}

_CONSTANTS = {"mtE": math.e, "mtPI": math.pi}
OPERATORS = frozenset({"mtCONST", "mtVAR", *_CONSTANTS, *_UNARY, *_BINARY})
# Operators nested deeper than this are refused when parsing: evaluation recurses once per level
# (a sum of 50 terms written as a chain of mtADD is 50 deep).
MAX_DEPTH = 100


@dataclass(frozen=True)
class MathTree:
    """One node of an expression tree; picklable, evaluates on floats or NumPy arrays.

    Calling the tree as `f(t, x, y, z)` evaluates it with those variables, which is the signature of
    `Scene.stop_formula`; `evaluate(env)` takes any variables (voxcraft's fitness trees use more).
    """

    op: str
    children: tuple[MathTree, ...] = ()
    value: float = 0.0  # mtCONST
    var: str = ""  # mtVAR

    def __call__(self, t=0.0, x=0.0, y=0.0, z=0.0):
        """Evaluates the tree at time t (s) and centre of mass (x, y, z) (m)."""
        return self.evaluate({"t": t, "x": x, "y": y, "z": z})

    def evaluate(self, env: dict):
        """Evaluates the tree.

        Args:
            env: variable name -> float or array (arrays broadcast).

        Returns:
            A float, or an array when any variable is an array.

        Raises:
            SceneError: a variable the tree uses is missing from env.
        """
        with np.errstate(all="ignore"):
            out = self._eval(env)
        return float(out) if np.ndim(out) == 0 else np.asarray(out, dtype=float)

    def _eval(self, env: dict):
        if self.op == "mtCONST":
            return self.value
        if self.op == "mtVAR":
            if self.var not in env:
                raise SceneError(f"math tree variable '{self.var}' has no value (have {sorted(env)})")
            return env[self.var]
        if self.op in _CONSTANTS:
            return _CONSTANTS[self.op]
        args = [c._eval(env) for c in self.children]
        if self.op in _UNARY:
            return _UNARY[self.op](*args)
        return _BINARY[self.op](*args)

    def variables(self) -> frozenset[str]:
        """Returns the names of the variables the tree reads."""
        if self.op == "mtVAR":
            return frozenset({self.var})
        return frozenset().union(*(c.variables() for c in self.children))

    def to_xml(self, indent: str = "") -> str:
        """Returns the tree as voxcraft XML elements, one per line."""
        if self.op == "mtCONST":
            return f"{indent}<mtCONST>{float(self.value)!r}</mtCONST>"
        if self.op == "mtVAR":
            return f"{indent}<mtVAR>{self.var}</mtVAR>"
        if not self.children:
            return f"{indent}<{self.op}/>"
        inner = "\n".join(c.to_xml(indent + "  ") for c in self.children)
        return f"{indent}<{self.op}>\n{inner}\n{indent}</{self.op}>"


def parse_math_tree(el: ET.Element, path: str, parse_number) -> MathTree:
    """Parses a formula element (e.g. StopConditionFormula) that holds one operator element.

    Args:
        el: the container element.
        path: its element path, for messages.
        parse_number: callable(text, path) -> float used for mtCONST.

    Raises:
        SceneError: no operator, an unknown operator, a wrong number of operands, or operators
            nested deeper than MAX_DEPTH.
    """
    nodes = list(el)
    if len(nodes) != 1:
        raise SceneError(f"{path}: a formula needs exactly one operator element, found {len(nodes)}")
    _check_depth(nodes[0], f"{path}/{nodes[0].tag}")
    return _parse_node(nodes[0], f"{path}/{nodes[0].tag}", parse_number)


def _check_depth(el: ET.Element, path: str) -> None:
    """Refuses trees deeper than MAX_DEPTH, walking them without recursion."""
    stack = [(el, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise SceneError(f"{path}: operators nested more than {MAX_DEPTH} deep "
                             f"(<{node.tag}> at depth {depth})")
        stack.extend((child, depth + 1) for child in node)


def _parse_node(el: ET.Element, path: str, parse_number) -> MathTree:
    op = el.tag
    if op not in OPERATORS:
        raise SceneError(f"{path}: unknown math-tree operator '{op}'")
    if op == "mtCONST":
        return MathTree(op, value=parse_number(el.text, path))
    if op == "mtVAR":
        name = (el.text or "").strip()
        if not name:
            raise SceneError(f"{path}: mtVAR names no variable")
        return MathTree(op, var=name)
    want = 0 if op in _CONSTANTS else 1 if op in _UNARY else 2
    kids = list(el)
    if len(kids) != want:
        raise SceneError(f"{path}: {op} takes {want} operand(s), got {len(kids)}")
    return MathTree(op, tuple(_parse_node(k, f"{path}/{k.tag}", parse_number) for k in kids))


def first_stop_time(tree: MathTree, t_max: float = 1e4) -> float | None:
    """Returns the first t >= 0 at which a formula of t alone becomes > 0, or None.

    Scans at 1 ms resolution up to 10 s, then at 0.1 s up to `t_max`, and refines the crossing by
    bisection; the result is rounded to 1e-12 s.
    """
    for grid in (np.linspace(0.0, 10.0, 10_001), np.linspace(10.0, t_max, 100_000)):
        values = np.broadcast_to(tree(t=grid), grid.shape)
        above = np.flatnonzero(values > 0)
        if above.size == 0:
            continue
        i = int(above[0])
        if i == 0:
            return float(grid[0])
        lo, hi = float(grid[i - 1]), float(grid[i])
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if tree(t=mid) > 0:
                hi = mid
            else:
                lo = mid
        return round(hi, 12)
    return None


def stop_after(time_s: float) -> MathTree:
    """Returns the formula `t - time_s`, voxcraft's way of stopping at a fixed time."""
    return MathTree("mtSUB", (MathTree("mtVAR", var="t"), MathTree("mtCONST", value=float(time_s))))
