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

__all__ = ["DualBall", "Dual2Ball", "dual_inputs", "dual2_inputs"]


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


class Dual2Ball:
    """A ball with its gradient and Hessian (second-order forward mode), sparse: ``g`` maps a parameter to its
    partial derivative, ``h`` a pair ``(a, b)`` with ``a <= b`` to the mixed second partial derivative (absent:
    exactly zero).  As with :class:`DualBall`, evaluated on balls over a box every ``h[(a, b)]`` encloses that
    second derivative's values on the box (the chain rule in ball arithmetic)."""

    __slots__ = ("v", "g", "h")

    def __init__(self, v: Any, g: dict[int, arb] | None = None, h: dict[tuple[int, int], arb] | None = None
                 ) -> None:
        self.v = v if isinstance(v, arb) else arb(v)
        self.g = {} if g is None else g
        self.h = {} if h is None else h

    def grad(self, i: int) -> arb:
        return self.g.get(i, arb(0))

    def hess(self, a: int, b: int) -> arb:
        return self.h.get((a, b) if a <= b else (b, a), arb(0))

    @staticmethod
    def _lift(o: Any) -> Dual2Ball:
        return o if isinstance(o, Dual2Ball) else Dual2Ball(o)

    def __add__(self, o: Any) -> Dual2Ball:
        o = Dual2Ball._lift(o)
        g = dict(self.g)
        for k, x in o.g.items():
            g[k] = g[k] + x if k in g else x
        h = dict(self.h)
        for k, x in o.h.items():
            h[k] = h[k] + x if k in h else x
        return Dual2Ball(self.v + o.v, g, h)

    __radd__ = __add__

    def __neg__(self) -> Dual2Ball:
        return Dual2Ball(-self.v, {k: -x for k, x in self.g.items()}, {k: -x for k, x in self.h.items()})

    def __sub__(self, o: Any) -> Dual2Ball:
        return self + (-Dual2Ball._lift(o))

    def __rsub__(self, o: Any) -> Dual2Ball:
        return Dual2Ball._lift(o) + (-self)

    def __mul__(self, o: Any) -> Dual2Ball:
        if not isinstance(o, Dual2Ball):
            return Dual2Ball(self.v * o, {k: x * o for k, x in self.g.items()},
                             {k: x * o for k, x in self.h.items()})
        # d2(xy)/da db = x_ab y + x y_ab + x_a y_b + x_b y_a
        g = {k: x * o.v for k, x in self.g.items()}
        for k, y in o.g.items():
            g[k] = g[k] + self.v * y if k in g else self.v * y
        h = {k: x * o.v for k, x in self.h.items()}
        for k, y in o.h.items():
            h[k] = h[k] + self.v * y if k in h else self.v * y
        for a, xa in self.g.items():
            for b, yb in o.g.items():
                k = (a, b) if a <= b else (b, a)
                term = xa * yb
                if a == b:
                    term = term + term  # x_a y_a + x_a y_a
                h[k] = h[k] + term if k in h else term
        return Dual2Ball(self.v * o.v, g, h)

    __rmul__ = __mul__

    def reciprocal(self) -> Dual2Ball:
        """``1 / x``: gradient ``-x_a / x^2``, Hessian ``2 x_a x_b / x^3 - x_ab / x^2``."""
        inv = 1 / self.v
        inv2 = inv * inv
        g = {k: -x * inv2 for k, x in self.g.items()}
        h = {k: -x * inv2 for k, x in self.h.items()}
        keys = sorted(self.g)
        for p, a in enumerate(keys):
            for b in keys[p:]:
                term = 2 * self.g[a] * self.g[b] * inv2 * inv
                h[(a, b)] = h[(a, b)] + term if (a, b) in h else term
        return Dual2Ball(inv, g, h)

    def __truediv__(self, o: Any) -> Dual2Ball:
        if not isinstance(o, Dual2Ball):
            return Dual2Ball(self.v / o, {k: x / o for k, x in self.g.items()},
                             {k: x / o for k, x in self.h.items()})
        return self * o.reciprocal()

    def __rtruediv__(self, o: Any) -> Dual2Ball:
        return self.reciprocal() * o


def dual2_inputs(values: Sequence[arb], slopes: Sequence[float], moving: Sequence[int]) -> list[Dual2Ball]:
    """As :func:`dual_inputs`, second order: ``x_j`` with gradient ``slopes[j]`` along its own ``u_j`` (the
    index ``q`` of ``j`` in ``moving``) and a zero Hessian (the inputs are affine in ``u``)."""
    where = {j: q for q, j in enumerate(moving)}
    return [Dual2Ball(v, {where[j]: arb(float(slopes[j]))}) if j in where else Dual2Ball(v)
            for j, v in enumerate(values)]
