"""The delay grid a design uses: the measured one, or the bus model's (docs/bus.md, "Designing from the model")."""

from __future__ import annotations

from dataclasses import dataclass

from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.network.delays import delay_model


@dataclass(frozen=True)
class DelayGrid:
    """Delays [T0], ascending, with their probabilities; ``source`` is 'measured' or 'profibus'."""

    delays: tuple[int, ...]
    probabilities: tuple[float, ...]
    source: str


def design_grid(spec: PlantSpec) -> DelayGrid:
    """The delays and probabilities to design with.

    The measured ``network.delays`` when given (the bus model is then only
    compared with them, by ``maglevctl bus``); otherwise the closed-form
    distribution of ``network.profibus`` at the spec's T0.

    Raises
    ------
    SpecError
        If the model's largest delay does not fit the spec's N (delays must lie in 1..N-1).
    """
    net = spec.network
    if net.delays is not None:
        pairs = sorted(zip(net.delays, net.delay_probabilities))
        return DelayGrid(tuple(d for d, _ in pairs), tuple(p for _, p in pairs), "measured")
    assert net.profibus is not None  # the spec's validator requires one of the two

    model = delay_model(net.profibus, spec.sampling.T0)
    N = spec.sampling.N
    if model.d_max > N - 1:
        raise SpecError(
            f"the bus model's delays reach {model.d_max} T0 ({model.D_max * 1e3:.3g} ms from FREEZE to UNSYNC), "
            f"beyond 1..N-1 = 1..{N - 1}: sampling.N must be at least {model.N_min}",
            path="network.profibus",
        )
    if N < model.N_min:
        raise SpecError(
            f"one period of N T0 = {N * spec.sampling.T0 * 1e3:.3g} ms cannot hold the bus traffic of a period "
            f"(FREEZE to the end of the UNSYNC cycle): sampling.N must be at least {model.N_min}",
            path="network.profibus",
        )
    return DelayGrid(model.delays, model.probabilities, "profibus")
