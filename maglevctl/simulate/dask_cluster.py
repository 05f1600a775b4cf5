"""Monte Carlo on an existing Dask distributed cluster.

The runs are cut into the same batches as :func:`maglevctl.simulate.engine.monte_carlo`
and each batch is one task calling :func:`~maglevctl.simulate.engine.run_batch`.
Because every run draws from its own seeded stream and the batched numerics
are batch-independent (see :mod:`maglevctl.simulate.engine`), the merged result
is bit for bit the one a local run gives, whatever the workers or the order
in which batches finish.
"""

from __future__ import annotations

from collections.abc import Callable

from distributed import Client, as_completed

from maglevctl.simulate.engine import DEFAULT_CHUNK, Experiment, MonteCarloResult, chunks, merge, run_batch
from maglevctl.domain.errors import MaglevError

#: Seconds to wait for the scheduler before giving up on the address.
CONNECT_TIMEOUT_S = 10


class SchedulerError(MaglevError, ConnectionError):
    """The Dask scheduler cannot be reached.  Exit code 2."""


def monte_carlo_dask(
    exp: Experiment,
    runs: int,
    seed: int,
    address: str,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[int], None] | None = None,
    keep_traces: bool = False,
) -> MonteCarloResult:
    """Run ``runs`` runs of ``exp`` on the Dask scheduler at ``address``.

    Raises
    ------
    SchedulerError
        If no scheduler answers at ``address``.
    """
    try:
        client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    with client:
        futures = [client.submit(run_batch, exp, list(r), seed, keep_traces, pure=False) for r in chunks(runs, chunk)]
        parts = []
        for fut in as_completed(futures):
            part = fut.result()
            parts.append(part)
            if progress is not None:
                progress(len(part.runs))
    return merge(seed, runs, parts)
