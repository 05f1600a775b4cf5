"""Synthetic open-circuit logs for identifying the motional-EMF constant Q.

Simulates a maglev whose coil circuit is open while an engineer moves the
levitated magnet by hand (docs/method.md §6): no current flows, so the coil voltage
is exactly ``v = Q dz/dt``.  The hand motion is a smooth random signal (a sum
of sinusoids between :data:`F_LOW` and :data:`F_HIGH` hertz with random
phases, a few millimetres peak to peak) that fades in and out over
:data:`RAMP_S` seconds, so the magnet starts and ends at rest.  Both channels
get white Gaussian noise and are then quantised by an ADC (16 bits over
+/-10 V by default); the position channel is the sensor voltage
``y = K3 (z0 + z)``.  The velocity is differentiated analytically, so the
true Q is known exactly.

Run as a script to write both log formats (see ``docs/identify.md``)::

    python examples/generate_q_log.py out/q_log --seed 1 --q 0.5

writes ``out/q_log.h5`` and ``out/q_log.csv``.  Tests import
:func:`simulate_q_log`, :func:`write_hdf5` and :func:`write_csv`.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Band of the hand motion [Hz]: a hand moves a magnet at a few hertz.
F_LOW, F_HIGH = 0.5, 4.0
#: Sinusoids summed to make the random motion.
N_TONES = 12
#: Fade in / fade out duration [s] (raised-cosine ramps).
RAMP_S = 1.0
#: Sensor output at the nominal air gap [V] (the offset z0 * K3).
SENSOR_OFFSET_V = 1.5


@dataclass(frozen=True)
class QLog:
    """A simulated log.

    Attributes
    ----------
    time : numpy.ndarray
        Sample times [s].
    position_V : numpy.ndarray
        Position sensor output [V] (noisy, quantised).
    voltage : numpy.ndarray
        Open-circuit coil voltage [V] (noisy, quantised).
    z, z_dot : numpy.ndarray
        True displacement [m] and velocity [m/s].
    Q, K3 : float
        True motional-EMF constant [V s/m] and sensor gain [V/m].
    """

    time: np.ndarray
    position_V: np.ndarray
    voltage: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    Q: float
    K3: float

    @property
    def position_m(self) -> np.ndarray:
        """Position converted to metres as an engineer would log it [m]."""
        return self.position_V / self.K3


def _quantise(x: np.ndarray, bits: int, full_scale: float) -> np.ndarray:
    """Round to the ADC grid of ``bits`` over +/- ``full_scale`` volts, clipped."""
    lsb = 2.0 * full_scale / 2**bits
    return np.clip(np.round(x / lsb) * lsb, -full_scale, full_scale - lsb)


def simulate_q_log(
    seed: int,
    *,
    Q: float = 0.5,
    K3: float = 680.0,
    duration: float = 10.0,
    sample_rate: float = 1000.0,
    amplitude: float = 2e-3,
    position_noise_V: float = 2e-3,
    voltage_noise_V: float = 1e-3,
    voltage_offset_V: float = 0.0,
    voltage_lag_s: float = 0.0,
    adc_bits: int = 16,
    adc_range_V: float = 10.0,
) -> QLog:
    """Simulate an open-circuit log of a hand-moved maglev.

    Parameters
    ----------
    seed : int
        Seed of the random generator (motion and noise).
    Q : float
        True motional-EMF constant [V s/m].
    K3 : float
        Position sensor gain [V/m].
    duration : float
        Log length [s].
    sample_rate : float
        Sample rate [Hz].
    amplitude : float
        RMS of the hand motion [m] (peaks are about three times larger).
    position_noise_V, voltage_noise_V : float
        Standard deviation of the white noise on each channel [V], before
        quantisation.
    voltage_offset_V : float
        Constant offset added to the voltage channel [V].
    voltage_lag_s : float
        Delay of the voltage channel behind the true EMF [s] (to test the
        structure warnings); 0 for an ideal acquisition.
    adc_bits, adc_range_V : int, float
        ADC resolution and full scale (+/- volts) of both channels.

    Returns
    -------
    QLog
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration * sample_rate))
    t = np.arange(n) / sample_rate
    freqs = rng.uniform(F_LOW, F_HIGH, N_TONES)
    phases = rng.uniform(0.0, 2 * np.pi, N_TONES)
    # Equal-amplitude tones: RMS of the sum is a * sqrt(N_TONES / 2).
    a = amplitude / np.sqrt(N_TONES / 2.0)

    def motion(tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arg = 2 * np.pi * np.outer(tt, freqs) + phases
        s = a * np.sin(arg).sum(axis=1)
        s_dot = a * (2 * np.pi * freqs * np.cos(arg)).sum(axis=1)
        # Raised-cosine fade in and out, and its derivative.
        up = np.clip(tt / RAMP_S, 0.0, 1.0)
        down = np.clip((duration - tt) / RAMP_S, 0.0, 1.0)
        e_up, e_down = 0.5 - 0.5 * np.cos(np.pi * up), 0.5 - 0.5 * np.cos(np.pi * down)
        inside_up = (tt > 0) & (tt < RAMP_S)
        inside_down = (tt > duration - RAMP_S) & (tt < duration)
        de_up = np.where(inside_up, 0.5 * np.pi / RAMP_S * np.sin(np.pi * up), 0.0)
        de_down = np.where(inside_down, -0.5 * np.pi / RAMP_S * np.sin(np.pi * down), 0.0)
        env = e_up * e_down
        d_env = de_up * e_down + e_up * de_down
        return env * s, d_env * s + env * s_dot

    z, z_dot = motion(t)
    _, z_dot_lagged = motion(t - voltage_lag_s) if voltage_lag_s else (z, z_dot)
    y = K3 * z + SENSOR_OFFSET_V + position_noise_V * rng.standard_normal(n)
    v = Q * z_dot_lagged + voltage_offset_V + voltage_noise_V * rng.standard_normal(n)
    return QLog(
        time=t,
        position_V=_quantise(y, adc_bits, adc_range_V),
        voltage=_quantise(v, adc_bits, adc_range_V),
        z=z,
        z_dot=z_dot,
        Q=Q,
        K3=K3,
    )


def write_hdf5(path: str | Path, log: QLog, position_units: str = "V") -> None:
    """Write ``log`` as HDF5: datasets ``time``, ``position``, ``voltage``.

    ``position`` carries a ``units`` attribute, ``"V"`` (sensor volts) or
    ``"m"``.
    """
    import h5py

    with h5py.File(path, "w") as f:
        f.create_dataset("time", data=log.time).attrs["units"] = "s"
        pos = log.position_V if position_units == "V" else log.position_m
        f.create_dataset("position", data=pos).attrs["units"] = position_units
        f.create_dataset("voltage", data=log.voltage).attrs["units"] = "V"


def write_csv(path: str | Path, log: QLog, position_units: str = "V") -> None:
    """Write ``log`` as CSV with header ``time,position_<units>,voltage``.

    Numbers are written with Python's shortest round-tripping ``repr``, so
    the CSV holds exactly the same values as the HDF5 file.
    """
    pos = log.position_V if position_units == "V" else log.position_m
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time", f"position_{position_units}", "voltage"])
        for row in zip(log.time.tolist(), pos.tolist(), log.voltage.tolist(), strict=True):
            w.writerow([repr(x) for x in row])


def main(argv: list[str] | None = None) -> None:
    """Command line: write ``<stem>.h5`` and ``<stem>.csv``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stem", type=Path, help="output path without extension")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--q", type=float, default=0.5, help="true Q [V s/m]")
    p.add_argument("--k3", type=float, default=680.0, help="sensor gain K3 [V/m]")
    p.add_argument("--duration", type=float, default=10.0, help="[s]")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz]")
    p.add_argument("--amplitude", type=float, default=2e-3, help="RMS hand motion [m]")
    p.add_argument("--position-noise", type=float, default=2e-3, help="[V]")
    p.add_argument("--voltage-noise", type=float, default=1e-3, help="[V]")
    p.add_argument("--position-units", choices=["V", "m"], default="V")
    a = p.parse_args(argv)
    log = simulate_q_log(
        a.seed,
        Q=a.q,
        K3=a.k3,
        duration=a.duration,
        sample_rate=a.rate,
        amplitude=a.amplitude,
        position_noise_V=a.position_noise,
        voltage_noise_V=a.voltage_noise,
    )
    a.stem.parent.mkdir(parents=True, exist_ok=True)
    write_hdf5(a.stem.with_suffix(".h5"), log, a.position_units)
    write_csv(a.stem.with_suffix(".csv"), log, a.position_units)
    print(f"wrote {a.stem.with_suffix('.h5')} and {a.stem.with_suffix('.csv')} (true Q = {a.q} V s/m)")


if __name__ == "__main__":
    main()
