"""Profibus-DP bus timing of a single master (docs/bus.md, "The bus").

Every time here is first counted in bit times (t_bit = 1 / baud), as the
standard and the configuration tools count them, then converted to seconds.

A DP message cycle with one slave is the synchronisation pause, the request
telegram with the outputs, the slave's response time, the response telegram
with the inputs and the master's idle time:

    T_MC = T_SYN + (99 + 11 out) + T_SDR + (99 + 11 in) + T_ID1

(an SD2 telegram without SAPs has 9 bytes of frame, 11 bits per byte).  The
bus cycle is the token the single master passes to itself, a GAP update
(worst case: no station answers, the master waits the slot time) and every
slave's message cycle:

    T_BC = (T_SYN + 33 + T_ID2) + (T_SYN + 66 + T_SL) + sum_i T_MC,i

The published estimate T_BC ~ (380 + 300 slaves + 11 bytes) t_bit + 75 us
(+-10 % above 500 kbit/s) is :func:`estimate_bus_cycle`.
"""

from __future__ import annotations

from dataclasses import dataclass

from maglevctl.domain.spec.model import Profibus
from maglevctl.domain.spec.model import PROFIBUS_BAUD_RATES

#: Bits of one byte on the wire: start, 8 data, parity, stop.
BITS_PER_BYTE = 11
#: SD1 telegram (no data; the GAP update's status request): 6 bytes.
SD1_BITS = 6 * BITS_PER_BYTE
#: Frame of an SD2 telegram without SAPs (cyclic Data_Exchange): 9 bytes.
SD2_FRAME_BITS = 9 * BITS_PER_BYTE
#: Frame of an SD2 telegram with both SAPs (Global_Control): 11 bytes.
SD2_SAP_FRAME_BITS = 11 * BITS_PER_BYTE
#: SD4 token telegram: 3 bytes.
SD4_BITS = 3 * BITS_PER_BYTE
#: Data of a Global_Control telegram (FREEZE, SYNC, UNSYNC): control command and group select.
GLOBAL_CONTROL_BYTES = 2

#: The published estimate's constants: (380 + 300 slaves + 11 bytes) t_bit + 75 us.
ESTIMATE_BASE_BITS = 380
ESTIMATE_PER_SLAVE_BITS = 300
ESTIMATE_OVERHEAD_S = 75e-6


@dataclass(frozen=True)
class MessageCycle:
    """One slave's Data_Exchange message cycle.

    ``bits`` uses the slave's response time ``tsdr``; ``bits_worst`` the
    latest response the bus parameters allow (max T_SDR).
    """

    slave: str
    inputs: int
    outputs: int
    tsdr: int
    bits: int
    bits_worst: int


@dataclass(frozen=True)
class BusTiming:
    """The timing of one single-master Profibus-DP configuration.

    Times in bit times (``*_bits``) with their values in seconds as
    properties; ``t_bit`` [s].
    """

    baud: int
    parameters: dict[str, int]
    defaulted: tuple[str, ...]
    message_cycles: tuple[MessageCycle, ...]
    token_bits: int
    gap_bits: int
    global_control_bits: int

    @property
    def t_bit(self) -> float:
        """Bit time [s]."""
        return 1.0 / self.baud

    @property
    def messages_bits(self) -> int:
        """Every slave's message cycle, summed [bit times]."""
        return sum(m.bits for m in self.message_cycles)

    @property
    def cycle_bits(self) -> int:
        """Bus cycle T_BC: token, GAP update and every message cycle [bit times]."""
        return self.token_bits + self.gap_bits + self.messages_bits

    @property
    def cycle_worst_bits(self) -> int:
        """Bus cycle with every slave answering at max T_SDR [bit times]."""
        return self.token_bits + self.gap_bits + sum(m.bits_worst for m in self.message_cycles)

    @property
    def global_control_with_idle_bits(self) -> int:
        """A Global_Control broadcast and the idle T_ID2 after it (nobody answers) [bit times]."""
        return self.global_control_bits + self.parameters["t_id2"]

    @property
    def cycle_s(self) -> float:
        return self.cycle_bits * self.t_bit

    @property
    def messages_s(self) -> float:
        return self.messages_bits * self.t_bit

    @property
    def token_gap_s(self) -> float:
        """Token and GAP update: the part of a bus cycle after the last slave [s]."""
        return (self.token_bits + self.gap_bits) * self.t_bit

    @property
    def global_control_s(self) -> float:
        """The Global_Control telegram alone, to its last bit [s]."""
        return self.global_control_bits * self.t_bit

    @property
    def global_control_with_idle_s(self) -> float:
        return self.global_control_with_idle_bits * self.t_bit

    @property
    def n_slaves(self) -> int:
        return len(self.message_cycles)

    @property
    def total_bytes(self) -> int:
        """Input and output bytes of every slave together."""
        return sum(m.inputs + m.outputs for m in self.message_cycles)

    @property
    def estimate_s(self) -> float:
        """The published estimate of the bus cycle for this configuration [s]."""
        return estimate_bus_cycle(self.n_slaves, self.total_bytes, self.baud)


def message_cycle_bits(inputs: int, outputs: int, t_syn: int, tsdr: int, t_id1: int) -> int:
    """T_MC = T_SYN + (99 + 11 outputs) + T_SDR + (99 + 11 inputs) + T_ID1 [bit times]."""
    return t_syn + 2 * SD2_FRAME_BITS + BITS_PER_BYTE * (inputs + outputs) + tsdr + t_id1


def estimate_bus_cycle(slaves: int, total_bytes: int, baud: float) -> float:
    """The published estimate (380 + 300 slaves + 11 bytes) / baud + 75 us [s].

    ``total_bytes`` counts every slave's inputs and outputs together.  Stated
    to +-10 % above 500 kbit/s.
    """
    bits = ESTIMATE_BASE_BITS + ESTIMATE_PER_SLAVE_BITS * slaves + BITS_PER_BYTE * total_bytes
    return bits / baud + ESTIMATE_OVERHEAD_S


def bus_timing(profibus: Profibus) -> BusTiming:
    """Message cycles, token, GAP and Global_Control times of a configuration."""
    p = profibus.parameters
    cycles = []
    for s in profibus.slaves:
        tsdr = p["tsdr"] if s.tsdr is None else s.tsdr
        cycles.append(MessageCycle(
            slave=s.name, inputs=s.inputs, outputs=s.outputs, tsdr=tsdr,
            bits=message_cycle_bits(s.inputs, s.outputs, p["t_syn"], tsdr, p["t_id1"]),
            bits_worst=message_cycle_bits(s.inputs, s.outputs, p["t_syn"], p["max_tsdr"], p["t_id1"]),
        ))
    return BusTiming(
        baud=profibus.baud,
        parameters=dict(p),
        defaulted=profibus.defaulted,
        message_cycles=tuple(cycles),
        # The lone master passes the token to itself, then idles T_ID2 (no reply).
        token_bits=p["t_syn"] + SD4_BITS + p["t_id2"],
        # Worst case of a GAP update: a status request nobody answers, waited out for the slot time.
        gap_bits=p["t_syn"] + SD1_BITS + p["slot_time"],
        global_control_bits=p["t_syn"] + SD2_SAP_FRAME_BITS + BITS_PER_BYTE * GLOBAL_CONTROL_BYTES,
    )


def minimum_baud(slaves: int, total_bytes: int, cycle: float) -> tuple[float, int | None]:
    """The bit rate the published estimate needs for a bus cycle of ``cycle`` seconds, and the
    smallest standard rate at or above it (None if even 12 Mbit/s is too slow).

    Inverts :func:`estimate_bus_cycle`: rate > (380 + 300 slaves + 11 bytes) / (cycle - 75 us).
    """
    if cycle <= ESTIMATE_OVERHEAD_S:
        return float("inf"), None
    bits = ESTIMATE_BASE_BITS + ESTIMATE_PER_SLAVE_BITS * slaves + BITS_PER_BYTE * total_bytes
    needed = bits / (cycle - ESTIMATE_OVERHEAD_S)
    return needed, next((b for b in PROFIBUS_BAUD_RATES if b >= needed), None)
