"""Balls with their gradients: forward-mode derivatives that hold rigorously over a box.

A :class:`DualBall` is a value ``v`` (an :class:`flint.arb` ball) and a gradient ``g`` (one ball per
parameter, or ``None`` for a constant).  The arithmetic is the chain rule evaluated in ball
arithmetic, so when the inputs are balls over a box of parameters (each with its exact derivative
with respect to its own parameter) every output's ``v`` encloses the function's values on the box
and every ``g[i]`` encloses the partial derivative's values on the box.  That is what the
mean-value form of :mod:`maglevctl.certify.robust_proof` needs: ``f(p) - f(c)`` lies in
``sum_i (p_i - c_i) g_i(box)`` for every ``p`` of the box (the mean-value theorem, entrywise).

Only the operations the platform's physics uses are defined (``+ - * /`` with balls, floats and
other dual balls).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from flint import arb

__all__ = ["DualBall", "dual_inputs"]


class DualBall:
    """A ball and the balls of its partial derivatives (``g is None``: all zero)."""

    __slots__ = ("v", "g")

    def __init__(self, v: Any, g: list[arb] | None = None) -> None:
        self.v = v if isinstance(v, arb) else arb(v)
        self.g = g

    def grad(self, i: int) -> arb:
        """The i-th partial derivative (the zero ball for a constant)."""
        return arb(0) if self.g is None else self.g[i]

    def __add__(self, o: Any) -> DualBall:
        if not isinstance(o, DualBall):
            return DualBall(self.v + o, self.g)
        if self.g is None or o.g is None:
            return DualBall(self.v + o.v, o.g if self.g is None else self.g)
        return DualBall(self.v + o.v, [a + b for a, b in zip(self.g, o.g)])

    __radd__ = __add__

    def __neg__(self) -> DualBall:
        return DualBall(-self.v, None if self.g is None else [-a for a in self.g])

    def __sub__(self, o: Any) -> DualBall:
        return self + (-o)

    def __rsub__(self, o: Any) -> DualBall:
        return (-self) + o

    def __mul__(self, o: Any) -> DualBall:
        if not isinstance(o, DualBall):
            return DualBall(self.v * o, None if self.g is None else [a * o for a in self.g])
        if self.g is None and o.g is None:
            return DualBall(self.v * o.v)
        if self.g is None:
            return DualBall(self.v * o.v, [self.v * b for b in o.g])  # type: ignore[union-attr]
        if o.g is None:
            return DualBall(self.v * o.v, [a * o.v for a in self.g])
        return DualBall(self.v * o.v, [a * o.v + self.v * b for a, b in zip(self.g, o.g)])

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> DualBall:
        if not isinstance(o, DualBall):
            return DualBall(self.v / o, None if self.g is None else [a / o for a in self.g])
        inv = 1 / o.v
        q = self.v * inv
        if o.g is None:
            return DualBall(q, None if self.g is None else [a * inv for a in self.g])
        # d(a / b) = (da - (a / b) db) / b
        if self.g is None:
            return DualBall(q, [-(q * b) * inv for b in o.g])
        return DualBall(q, [(a - q * b) * inv for a, b in zip(self.g, o.g)])

    def __rtruediv__(self, o: Any) -> DualBall:
        return DualBall(o) / self


def dual_inputs(values: Sequence[arb], slopes: Sequence[float], moving: Sequence[int]) -> list[DualBall]:
    """Inputs ``x_j`` (balls) with ``d x_j / d u_q = slopes[j]`` for ``j = moving[q]`` and 0 otherwise: the
    gradient runs over the moving inputs only, in ``moving``'s order."""
    where = {j: q for q, j in enumerate(moving)}
    out = []
    for j, v in enumerate(values):
        if j in where:
            g = [arb(0)] * len(moving)
            g[where[j]] = arb(float(slopes[j]))
            out.append(DualBall(v, g))
        else:
            out.append(DualBall(v))
    return out
