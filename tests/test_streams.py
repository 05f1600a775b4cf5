"""The batch's run streams against NumPy's own construction.

Expected values: ``Generator(PCG64(SeedSequence(seed, spawn_key=(run,))))``
built by NumPy (``run_generator``), whose state and draws
:func:`maglevctl.simulate.streams.run_streams` must reproduce exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.simulate.streams import pcg64_states, run_generator, run_streams

#: Seeds and run indices at the edges of the one-word (32-bit) fast path.
EDGE_VALUES = [0, 1, 2, 5, 11, 255, 256, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1]


@pytest.mark.parametrize("seed", EDGE_VALUES)
def test_states_are_numpys(seed):
    runs = list(range(40)) + EDGE_VALUES + [123456789, 987654321]
    for run, (state, inc) in zip(runs, pcg64_states(seed, runs)):
        ref = run_generator(seed, run).bit_generator.state["state"]
        assert (state, inc) == (ref["state"], ref["inc"]), (seed, run)


@pytest.mark.parametrize("seed", [0, 7, 2**32 - 1, 2**32, 2**40 + 3])
def test_streams_draw_what_the_per_run_generators_draw(seed):
    runs = [0, 1, 9, 2**32 - 1, 2**32, 2**33 + 5]
    for run, rng in zip(runs, run_streams(seed, runs)):
        ref = run_generator(seed, run)
        np.testing.assert_array_equal(rng.standard_normal(17), ref.standard_normal(17))
        np.testing.assert_array_equal(rng.random(5), ref.random(5))
        assert rng.bit_generator.state == ref.bit_generator.state


def test_advancing_past_uniforms_is_drawing_them():
    # _draws advances a local-only run's generator past its delay uniforms (one 64-bit output each)
    # instead of drawing them: what follows must be the same.
    drawn, advanced = run_generator(3, 4), run_generator(3, 4)
    drawn.standard_normal(10)
    advanced.standard_normal(10)
    drawn.random(101)
    advanced.bit_generator.advance(101)
    np.testing.assert_array_equal(drawn.standard_normal(50), advanced.standard_normal(50))
