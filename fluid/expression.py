"""Safe scalar expressions of x, y, z (m) and t (s), evaluated with numpy.

Scenes give initial fields and boundary values as strings such as
``"where(y < 0.5 + 0.01*cos(2*pi*x), 1, 0)"``. The string is parsed with :mod:`ast` and only a
whitelist of node types, names and numpy functions is accepted, so no arbitrary code runs.
"""

import ast
from collections.abc import Callable

import numpy as np

#: numpy functions an expression may call
FUNCTIONS = {
    name: getattr(np, name)
    for name in (
        "sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh exp log log10 sqrt abs "
        "minimum maximum where clip floor ceil sign heaviside hypot"
    ).split()
}
#: constants an expression may use
CONSTANTS = {"pi": np.pi, "e": np.e}
#: variables an expression may use
VARIABLES = ("x", "y", "z", "t")

_NODES = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.Compare,
    ast.BoolOp,
    ast.Call,
    ast.Name,
    ast.Load,
    ast.Constant,
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.Pow,
    ast.Mod,
    ast.USub,
    ast.UAdd,
    ast.Lt,
    ast.LtE,
    ast.Gt,
    ast.GtE,
    ast.Eq,
    ast.NotEq,
    ast.And,
    ast.Or,
    ast.BitAnd,
    ast.BitOr,
    ast.Invert,
)


def check_expression(text: str, field_name: str) -> ast.Expression:
    """Parse ``text`` and check it uses only whitelisted syntax and names.

    Raises:
        ValueError: starting with ``field_name``, naming the offending part.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{field_name}: must be a non-empty expression string (got {text!r})")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise ValueError(
            f"{field_name}: not a valid expression ({err.msg}) (got {text!r})"
        ) from None
    allowed = set(FUNCTIONS) | set(CONSTANTS) | set(VARIABLES)
    for node in ast.walk(tree):
        if not isinstance(node, _NODES):
            raise ValueError(
                f"{field_name}: {type(node).__name__} is not allowed in an expression "
                f"(got {text!r})"
            )
        if isinstance(node, ast.Call) and not (
            isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS and not node.keywords
        ):
            raise ValueError(
                f"{field_name}: only calls to {sorted(FUNCTIONS)} without keywords are allowed "
                f"(got {text!r})"
            )
        if isinstance(node, ast.Name) and node.id not in allowed:
            raise ValueError(
                f"{field_name}: unknown name {node.id!r}; allowed: {sorted(allowed)} (got {text!r})"
            )
        if isinstance(node, ast.Constant) and not isinstance(node.value, int | float):
            raise ValueError(f"{field_name}: only numbers are allowed as constants (got {text!r})")
    return tree


def compile_expression(text: str, field_name: str = "expression") -> Callable:
    """A function ``f(x, t=0.0)`` of coordinates ``x`` (shape (3, n)) returning shape (n,)."""
    code = compile(check_expression(text, field_name), f"<{field_name}>", "eval")
    namespace = {"__builtins__": {}, **FUNCTIONS, **CONSTANTS}

    def evaluate(x: np.ndarray, t: float = 0.0) -> np.ndarray:
        values = eval(code, namespace, {"x": x[0], "y": x[1], "z": x[2], "t": t})  # noqa: S307
        return np.broadcast_to(np.asarray(values, dtype=np.float64), x.shape[1:]).copy()

    return evaluate


def depends_on_time(text: str) -> bool:
    """Whether the (valid) expression ``text`` uses ``t``: boundary data without it are
    interpolated once, not at every step."""
    tree = check_expression(text, "expression")
    return any(isinstance(node, ast.Name) and node.id == "t" for node in ast.walk(tree))
