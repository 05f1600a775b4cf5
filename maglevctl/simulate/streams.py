"""The runs' random streams, positioned without building a generator per run.

Run ``i`` of seed ``S`` draws from ``Generator(PCG64(SeedSequence(S,
spawn_key=(i,))))`` (:func:`run_generator`).
Building that object costs ~12 us per run (the SeedSequence hash in Python,
the PCG64 seeding and three objects), as much as drawing the run's 1200
noise samples, and it holds the GIL while the other thread's kernel waits
for it.  :func:`run_streams` computes the same PCG64 states for a whole
batch at once -- NumPy's SeedSequence mixing (NEP 19 fixes it: a seed's
stream does not change between releases) as uint32 arithmetic over the run
axis, then PCG64's 128-bit seeding step per run -- and sets them on one
generator in turn (~1 us each).

The states are NumPy's own: ``tests/test_streams.py`` compares every state
and the first draws with ``run_generator`` over seeds and run indices up to
the 32-bit limit; a seed or run index outside 32 bits (more than one entropy
word) takes ``run_generator`` itself.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

# numpy/random/bit_generator.pyx: SeedSequence's hash constants (Melissa O'Neill's seed_seq_fe)
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_MULT_L = 0xCA01F9DD
_MIX_MULT_R = 0x4973F715
_XSHIFT = 16
_MASK32 = 0xFFFFFFFF
_POOL_SIZE = 4
# numpy/random/src/pcg64: PCG_DEFAULT_MULTIPLIER_128
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_MASK128 = (1 << 128) - 1

U64 = NDArray[np.uint64]


class _Hash:
    """SeedSequence's running hash constant (its sequence does not depend on the data)."""

    def __init__(self, init: int, mult: int) -> None:
        self.value, self.mult = init, mult

    def mix(self, value: U64) -> U64:
        # hashmix: value ^= h; h *= MULT; value *= h; value ^= value >> 16 (all uint32)
        value = value ^ np.uint64(self.value)
        self.value = (self.value * self.mult) & _MASK32
        value = (value * np.uint64(self.value)) & np.uint64(_MASK32)
        return value ^ (value >> np.uint64(_XSHIFT))


def _mix(x: U64, y: U64) -> U64:
    # (MIX_MULT_L x - MIX_MULT_R y) mod 2^32, then the xorshift; uint64 holds the products exactly
    r = (np.uint64(_MIX_MULT_L) * x - np.uint64(_MIX_MULT_R) * y) & np.uint64(_MASK32)
    return r ^ (r >> np.uint64(_XSHIFT))


def _pool(seed: int, runs: U64) -> list[U64]:
    """SeedSequence(seed, spawn_key=(run,)).pool for every run: the entropy words are
    ``[seed, 0, 0, 0, run]`` (the run entropy is padded to the pool size when there is a spawn key)."""
    h = _Hash(_INIT_A, _MULT_A)
    zeros = np.zeros_like(runs)
    entropy = [zeros + np.uint64(seed), zeros, zeros, zeros, runs]
    mixer = [h.mix(entropy[i]) for i in range(_POOL_SIZE)]
    for i_src in range(_POOL_SIZE):
        for i_dst in range(_POOL_SIZE):
            if i_src != i_dst:
                mixer[i_dst] = _mix(mixer[i_dst], h.mix(mixer[i_src]))
    for i_src in range(_POOL_SIZE, len(entropy)):
        for i_dst in range(_POOL_SIZE):
            mixer[i_dst] = _mix(mixer[i_dst], h.mix(entropy[i_src]))
    return mixer


def _generate_state(pool: list[U64], n_words: int) -> list[U64]:
    """SeedSequence.generate_state(n_words, np.uint64), per run (little-endian pairs of uint32 words)."""
    h = _Hash(_INIT_B, _MULT_B)  # the same hash step as the mixing's, from its own constants
    words = [h.mix(pool[i % _POOL_SIZE]) for i in range(2 * n_words)]
    return [words[2 * k] | (words[2 * k + 1] << np.uint64(32)) for k in range(n_words)]


def pcg64_states(seed: int, runs: Sequence[int]) -> list[tuple[int, int]]:
    """PCG64's (state, inc) after seeding with ``SeedSequence(seed, spawn_key=(run,))``, per run.

    ``seed`` and every run index must be in [0, 2^32) (one entropy word each).
    """
    r = np.asarray(runs, dtype=np.uint64)
    s0, s1, i0, i1 = (w.tolist() for w in _generate_state(_pool(seed, r), 4))
    out = []
    for a, b, c, d in zip(s0, s1, i0, i1):
        # pcg64_set_seed -> pcg_setseq_128_srandom_r: state 0, inc (seq << 1) | 1, step, add, step
        initstate, initseq = (a << 64) | b, (c << 64) | d
        inc = ((initseq << 1) | 1) & _MASK128
        state = (inc + initstate) & _MASK128  # 0 * MULT + inc, then += initstate
        state = (state * _PCG_MULT + inc) & _MASK128
        out.append((state, inc))
    return out


def run_generator(seed: int, run: int) -> np.random.Generator:
    """The generator of run ``run``: the run-th child of ``SeedSequence(seed)``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run,))))


def _fits_one_word(value: int) -> bool:
    return 0 <= value <= _MASK32


def run_streams(seed: int, runs: Sequence[int]) -> Iterator[np.random.Generator]:
    """For each run in order, a generator positioned at the start of that run's stream.

    The same generator object is yielded each time, re-seeded: a run's draws
    must be taken before the next item is requested.  Its numbers are
    ``run_generator(seed, run)``'s.
    """
    runs = [int(r) for r in runs]
    if not (_fits_one_word(int(seed)) and all(_fits_one_word(r) for r in runs)):
        for run in runs:
            yield run_generator(int(seed), run)
        return
    rng = np.random.Generator(np.random.PCG64(0))
    bit_generator = rng.bit_generator
    for state, inc in pcg64_states(int(seed), runs):
        bit_generator.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
                               "has_uint32": 0, "uinteger": 0}
        yield rng
