"""Least-squares identification of the motional-EMF constant Q (docs/method.md §6).

With a coil's circuit open no current flows, so the electrical equation of
docs/method.md §2.1 reduces to ``v = Q dz/dt``: the coil voltage is the motional
EMF.  Given a log of air-gap position ``z`` [m] and open-circuit voltage
``v`` [V] on a uniform time grid, :func:`fit_motional_emf` estimates Q
[V s/m] by ordinary least squares of ``v`` on a Savitzky-Golay derivative of
``z``, and states how far the estimate can be trusted.

Honesty of the interval
-----------------------
Three things make the textbook OLS interval wrong here, and each is handled:

* **The regressor is noisy (errors in variables).**  Position noise passed
  through the derivative filter attenuates the OLS slope by the factor
  ``1 - n sigma_d^2 / S_xx``.  The position noise variance is estimated from
  the residual of a Savitzky-Golay smoothing of the same window (a projection,
  so ``E[r^2] = sigma^2 (1 - h_0)``), the derivative-noise variance follows
  from the filter coefficients, and the slope solves the corrected estimating
  equation ``sum x (v - Q x) + Q sum sigma_d^2 = 0``.  Logs whose motion is
  too small for that correction to be reliable are refused
  (:data:`MAX_REGRESSOR_NOISE_FRACTION`).
* **Filtered residuals are autocorrelated.**  The differentiated position
  noise is a moving average over the filter window, and real voltage noise is
  rarely white (anti-alias filters, mains hum).  The standard error is the
  sandwich (M-estimator) variance of that estimating equation, with its long-
  run variance from a flat-top HAC kernel whose flat part is the filter's
  whole support (``window - 1`` lags), so the filter-induced correlation,
  negative lobes included, is summed exactly.  The Student-t degrees of
  freedom are the smaller of ``n_eff - k`` (effective sample size
  ``n_eff = n * var_OLS / var_HAC``) and the kernel's equivalent degrees of
  freedom ``n / sum(w^2)``, so the noise of the variance estimate itself
  widens the interval.
  Fitting on a decimated sub-sample would also remove the correlation but
  throws away a factor ``window`` of data; the coverage tests
  (``tests/test_identify.py``) check the interval on seeded simulations.
* **The filter has a gain error.**  A cubic Savitzky-Golay derivative over a
  window of :data:`SG_WINDOW_S` (20 ms) under-reads a 5 Hz sinusoid by about
  2e-5 of its amplitude and a 10 Hz one by 4e-4: far below the statistical
  error for hand motion at a few hertz.  The filter's power-weighted gain
  error on the log's own motion spectrum is reported, and a warning is raised
  when it is not small compared to the standard error.

Structure left in the residuals (a lag between the channels, drift,
nonlinearity) invalidates any interval, so it is tested for and reported as
warnings: a Durbin-Watson statistic on residuals decimated by the filter
window (where the filter itself leaves no correlation), and a regression of
the residuals on ``d2z/dt2`` (a lag ``tau`` between voltage and velocity
shows up as ``v ~ Q dz/dt - Q tau d2z/dt2``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.signal import savgol_coeffs

from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.errors import DesignError

#: Savitzky-Golay window duration [s].  20 ms keeps the cubic derivative's
#: gain error below 3e-5 up to 5 Hz (hand motion) while averaging enough
#: samples to keep the derivative noise small (see the module docstring).
SG_WINDOW_S = 0.020
#: Savitzky-Golay polynomial order.  Cubic: for a symmetric window the
#: derivative is then exact for polynomials up to degree 4, so the gain error
#: grows only as (omega * window)^4.
SG_POLYORDER = 3
#: Fewest samples left for the regression after the filter has consumed
#: ``window - 1`` samples at the edges; below this the HAC variance and the
#: residual tests are meaningless.
MIN_FIT_SAMPLES = 50
#: Largest admissible spread of the sampling interval, relative to its median.
#: The Savitzky-Golay coefficients assume a uniform grid; 1 % jitter changes
#: the local derivative by at most about 1 % and averages out in the fit, but
#: gaps (dropped samples) do not.
MAX_DT_JITTER = 0.01
#: Largest admissible share of the regressor's power that is differentiated
#: position noise.  Beyond it the errors-in-variables correction is large and
#: itself uncertain, so the motion is "too small to identify Q".
MAX_REGRESSOR_NOISE_FRACTION = 0.1
#: Smallest admissible |Q| / standard error.  Below 3 the 95 % interval
#: contains values a factor of two apart (or zero): Q is not identified.
MIN_Q_T_STATISTIC = 3.0
#: |z| beyond which a residual test flags structure.  Tests are two-sided,
#: asymptotically normal; 4 gives a false-alarm rate of 6e-5 per test on a
#: clean log, so a warning means something.
STRUCTURE_Z_THRESHOLD = 4.0
#: Fewest decimated residuals for the decimated Durbin-Watson test.
MIN_DECIMATED_SAMPLES = 20
#: The filter's estimated gain error is flagged when it exceeds this share of
#: the relative standard error: the interval would then be noticeably biased.
MAX_FILTER_BIAS_SHARE = 0.25
#: A periodogram bin counts as motion, for the filter gain-error estimate,
#: when its power exceeds the expected position-noise power this many times
#: (an exponential variable exceeds 10 times its mean with probability 5e-5).
SIGNAL_BIN_RATIO = 10.0
#: Confidence level of the reported interval.
CONFIDENCE = 0.95


@dataclass(frozen=True)
class QFit:
    """Result of :func:`fit_motional_emf`.

    Attributes
    ----------
    Q : float
        Motional-EMF constant [V s/m], corrected for errors in variables.
    stderr : float
        Standard error of ``Q`` [V s/m]: sandwich variance of the corrected
        estimating equation with a flat-top HAC long-run variance.
    ci95 : tuple of float
        95 % confidence interval of ``Q`` [V s/m] (Student t, the smaller of
        ``n_eff - k`` and the kernel's equivalent degrees of freedom).
    offset : float or None
        Fitted voltage offset [V], ``None`` when no offset was fitted.
    offset_stderr : float or None
        Its HAC standard error [V].
    r_squared : float
        Coefficient of determination of the fit (centred when an offset is
        fitted, uncentred otherwise).
    residual_rms : float
        Root mean square of the residuals [V].
    n_samples : int
        Samples in the log.
    n_used : int
        Samples in the regression (the filter consumes ``window - 1`` at the
        edges).
    n_effective : float
        Effective sample size ``n_used * var_OLS / var_HAC``.
    sample_rate : float
        Sample rate [Hz] (median of the time steps).
    window : int
        Savitzky-Golay window [samples].
    polyorder : int
        Savitzky-Golay polynomial order.
    position_noise : float
        Estimated position noise standard deviation [m].
    eiv_attenuation : float
        Estimated errors-in-variables attenuation of the OLS slope (1 = none),
        which the corrected estimating equation removes.
    filter_gain_error : float
        Power-weighted relative gain error of the derivative filter on this
        log's motion spectrum (negative: under-reads).
    durbin_watson : float or None
        Durbin-Watson statistic of the residuals decimated by ``window``
        (2 for no correlation); ``None`` if too few decimated samples.
    lag : float
        Time lag of the voltage behind the velocity implied by the residuals'
        regression on ``d2z/dt2`` [s].
    lag_z : float
        That regression's z statistic (HAC).
    warnings : tuple of str
        Human-readable warnings: structure in the residuals, filter bias.
    time, velocity, voltage, residuals : numpy.ndarray
        The samples used [s, m/s, V, V], for plots.
    """

    Q: float
    stderr: float
    ci95: tuple[float, float]
    offset: float | None
    offset_stderr: float | None
    r_squared: float
    residual_rms: float
    n_samples: int
    n_used: int
    n_effective: float
    sample_rate: float
    window: int
    polyorder: int
    position_noise: float
    eiv_attenuation: float
    filter_gain_error: float
    durbin_watson: float | None
    lag: float
    lag_z: float
    warnings: tuple[str, ...]
    time: np.ndarray = field(repr=False, compare=False)
    velocity: np.ndarray = field(repr=False, compare=False)
    voltage: np.ndarray = field(repr=False, compare=False)
    residuals: np.ndarray = field(repr=False, compare=False)


def default_window(sample_rate: float, polyorder: int = SG_POLYORDER) -> int:
    """Savitzky-Golay window [samples] for a sample rate [Hz].

    The odd number of samples closest to :data:`SG_WINDOW_S` seconds, and at
    least ``polyorder + 2`` (the smallest window that smooths at all).
    """
    n = int(round(SG_WINDOW_S * sample_rate))
    if n % 2 == 0:
        n += 1
    smallest = polyorder + 2 if polyorder % 2 == 1 else polyorder + 1
    return max(n, smallest)


def _filter(x: np.ndarray, window: int, polyorder: int, deriv: int, dt: float) -> np.ndarray:
    """Savitzky-Golay filter, central points only ("valid": no edge fits)."""
    c = savgol_coeffs(window, polyorder, deriv=deriv, delta=dt, use="dot")
    return np.correlate(x, c, mode="valid")


def _flat_top_weight(lag: int, flat: int) -> float:
    """Trapezoidal kernel: 1 up to ``flat``, linear to 0 at ``2 flat + 1``."""
    return max(0.0, min(1.0, 1.0 - (lag - flat) / (flat + 1.0)))


def _kernel_weight_energy(flat: int, n: int) -> float:
    """``sum_{l=-L..L} w_l^2`` of the flat-top kernel (variance of the HAC)."""
    lags = min(2 * flat, n - 1)
    return 1.0 + 2.0 * sum(_flat_top_weight(lag, flat) ** 2 for lag in range(1, lags + 1))


def _hac_long_run(scores: np.ndarray, flat: int) -> np.ndarray:
    """Flat-top (trapezoidal) kernel long-run covariance of the rows of ``scores``.

    Lags up to ``flat`` get weight 1, so a moving average of that order (the
    filter-induced correlation) is summed exactly, including its negative
    lobes; the weight then falls linearly to 0 at ``2 flat + 1`` to catch
    slower correlation (coloured voltage noise) without a sharp truncation
    (Politis and Romano, J. Time Ser. Anal. 16, 1995).  A flat-top estimate
    need not be positive definite; where it is not, the Bartlett (Newey-West)
    estimate with bandwidth ``2 flat`` is used instead.
    """
    n = scores.shape[0]
    s = scores  # zero column means at the estimate (its estimating equations)
    lags = min(2 * flat, n - 1)
    gammas = [s.T @ s] + [s[lag:].T @ s[:-lag] for lag in range(1, lags + 1)]

    def kernel_sum(weight: Callable[[int], float]) -> np.ndarray:
        omega = gammas[0].copy()
        for lag in range(1, lags + 1):
            omega += weight(lag) * (gammas[lag] + gammas[lag].T)
        return omega

    omega = kernel_sum(lambda lag: _flat_top_weight(lag, flat))
    if np.linalg.eigvalsh(omega).min() <= 0.0:
        omega = kernel_sum(lambda lag: 1.0 - lag / (2 * flat + 1.0))
    return omega


def _hac_ols(
    X: np.ndarray, y: np.ndarray, flat: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """OLS with flat-top HAC covariance (:func:`_hac_long_run`).

    Returns
    -------
    beta, residuals, cov_hac, cov_ols
    """
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ beta
    xtx_inv = np.linalg.inv(X.T @ X)
    omega = _hac_long_run(X * resid[:, None], flat)
    cov_hac = xtx_inv @ omega @ xtx_inv
    dof = max(X.shape[0] - X.shape[1], 1)
    cov_ols = xtx_inv * float(resid @ resid) / dof
    return beta, resid, cov_hac, cov_ols


def _validate(time: np.ndarray, position: np.ndarray, voltage: np.ndarray) -> float:
    """Check the arrays; return the sampling interval [s]."""
    for name, a in (("time", time), ("position", position), ("voltage", voltage)):
        if a.ndim != 1:
            raise DesignError(f"{name} must be one-dimensional, got shape {a.shape}")
        if a.size == 0:
            raise DesignError(f"{name} is empty")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DesignError(f"{name} has a non-finite value ({a[bad[0]]}) at sample {bad[0]}")
    if not (time.size == position.size == voltage.size):
        raise DesignError(
            f"time, position and voltage have different lengths ({time.size}, {position.size}, {voltage.size})"
        )
    if time.size < 2:
        raise DesignError("fewer than 2 samples")
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0])
        kind = "repeated" if steps[i] == 0 else "decreasing"
        raise DesignError(f"time stamps are not strictly increasing: {kind} at sample {i + 1} (t = {float(time[i + 1])!r} s)")
    dt = float(np.median(steps))
    jitter = float(np.max(np.abs(steps - dt))) / dt
    if jitter > MAX_DT_JITTER:
        i = int(np.argmax(np.abs(steps - dt)))
        raise DesignError(
            f"time stamps are not uniformly spaced: step {steps[i]:.6g} s at sample {i + 1} "
            f"against a median of {dt:.6g} s (tolerance {MAX_DT_JITTER:.0%})"
        )
    return dt


def _filter_gain_error(velocity: np.ndarray, sigma_z: float, window: int, polyorder: int, dt: float) -> float:
    """Power-weighted relative gain error of the SG derivative on this motion.

    The filter's exact response to ``sin(omega t)`` is ``G(omega) omega``
    with ``G`` evaluated from the coefficients.  The motion's velocity
    spectrum is estimated from the periodogram of the filtered velocity, on
    the frequency bins where it exceeds :data:`SIGNAL_BIN_RATIO` times the
    expected periodogram of the differentiated position noise
    (``n sigma_z^2 G^2 omega^2``), minus that noise, divided by ``G^2``.
    """
    c = savgol_coeffs(window, polyorder, deriv=1, delta=dt, use="dot")
    k = np.arange(window) - (window - 1) / 2
    v = velocity - velocity.mean()
    power = np.abs(np.fft.rfft(v)) ** 2
    omega = 2 * np.pi * np.fft.rfftfreq(v.size, dt)
    keep = omega > 0
    omega, power = omega[keep], power[keep]
    gain = (np.sin(np.outer(omega, k) * dt) @ c) / omega
    noise = v.size * sigma_z**2 * (gain * omega) ** 2
    band = (power > SIGNAL_BIN_RATIO * noise) & (gain > 0.5)
    true_power = (power[band] - noise[band]) / gain[band] ** 2
    total = float(true_power.sum())
    return float((true_power * (gain[band] - 1.0)).sum() / total) if total > 0 else 0.0


@small_dense_blas
def fit_motional_emf(
    time: np.ndarray,
    position: np.ndarray,
    voltage: np.ndarray,
    *,
    fit_offset: bool = False,
    window: int | None = None,
    polyorder: int = SG_POLYORDER,
) -> QFit:
    """Fit ``voltage = Q * d(position)/dt (+ offset)`` on an open-circuit log.

    Parameters
    ----------
    time : numpy.ndarray
        Sample times [s], strictly increasing and uniformly spaced.
    position : numpy.ndarray
        Air-gap position [m] (sensor volts divided by K3).
    voltage : numpy.ndarray
        Open-circuit coil voltage [V].
    fit_offset : bool
        Also fit a constant voltage offset [V] (amplifier or ADC offset).
    window : int, optional
        Savitzky-Golay window [samples, odd]; default :func:`default_window`
        of the sample rate (:data:`SG_WINDOW_S` seconds).
    polyorder : int
        Savitzky-Golay polynomial order.

    Returns
    -------
    QFit

    Raises
    ------
    DesignError
        Malformed arrays, a log too short for the filter, non-uniform time
        stamps, or motion too small for Q to be identified.
    """
    time = np.asarray(time, dtype=float)
    position = np.asarray(position, dtype=float)
    voltage = np.asarray(voltage, dtype=float)
    dt = _validate(time, position, voltage)
    sample_rate = 1.0 / dt
    if window is None:
        window = default_window(sample_rate, polyorder)
    if window % 2 == 0 or window <= polyorder:
        raise DesignError(f"Savitzky-Golay window must be odd and exceed the polynomial order {polyorder}, got {window}")
    n_samples = time.size
    need = window - 1 + MIN_FIT_SAMPLES
    if n_samples < need:
        raise DesignError(
            f"log too short: {n_samples} samples, the derivative filter ({window} samples) "
            f"and the fit need at least {need}"
        )
    if np.ptp(position) == 0.0:
        raise DesignError("position is constant: no motion, Q cannot be identified")

    half = (window - 1) // 2
    sl = slice(half, n_samples - half)
    velocity = _filter(position, window, polyorder, 1, dt)
    accel = _filter(position, window, polyorder, 2, dt)
    smooth = _filter(position, window, polyorder, 0, dt)
    t_used, v_used = time[sl], voltage[sl]
    n_used = velocity.size

    # Position noise from the smoothing residual r: the SG smoother is a
    # projection, so E[r^2] = sigma_z^2 (1 - h_0), and the differentiated
    # noise has variance sigma_z^2 * sum(c1^2).  Per sample, kappa * r_t^2 is
    # an unbiased estimate of that variance.
    h0 = float(savgol_coeffs(window, polyorder, deriv=0, use="dot")[half])
    c1 = savgol_coeffs(window, polyorder, deriv=1, delta=dt, use="dot")
    r_smooth = position[sl] - smooth
    sigma_z = math.sqrt(float(np.mean(r_smooth**2)) / (1.0 - h0))
    noise_d = float(c1 @ c1) / (1.0 - h0) * r_smooth**2

    # Partial the offset out (Frisch-Waugh-Lovell) so one slope equation remains.
    x = velocity - velocity.mean() if fit_offset else velocity
    y = v_used - v_used.mean() if fit_offset else v_used
    sxx = float(x @ x)
    noise_fraction = float(noise_d.sum()) / sxx if sxx > 0 else math.inf
    if noise_fraction > MAX_REGRESSOR_NOISE_FRACTION:
        raise DesignError(
            f"motion too small to identify Q: differentiated position noise is {noise_fraction:.0%} "
            f"of the velocity signal (limit {MAX_REGRESSOR_NOISE_FRACTION:.0%}); move the magnet more"
        )
    attenuation = 1.0 - noise_fraction

    # Errors-in-variables corrected estimating equation (an M-estimator):
    #   sum_t psi_t = 0,  psi_t = x_t y_t - Q (x_t^2 - noise_d_t).
    # Its sandwich variance LRV(psi) / (sum (x^2 - noise_d))^2 counts both the
    # voltage noise and the regressor noise, including the cancellation
    # between the noise in sum x^2 and in the noise estimate; psi is a moving
    # average of order window - 1 plus whatever the voltage noise brings, so
    # the flat-top HAC with flat part window - 1 sums it exactly.
    denom = sxx - float(noise_d.sum())
    q = float(x @ y) / denom
    psi = x * y - q * (x * x - noise_d)
    flat = window - 1
    lrv = float(_hac_long_run(psi[:, None], flat)[0, 0])
    stderr = math.sqrt(max(lrv, 0.0)) / denom
    offset = float(v_used.mean() - q * velocity.mean()) if fit_offset else None
    resid = v_used - q * velocity - (offset or 0.0)
    k = 2 if fit_offset else 1
    var_ols = float(resid @ resid) / max(n_used - k, 1) / sxx
    n_eff = n_used * var_ols / stderr**2 if stderr > 0 else float(n_used)
    n_eff = min(max(n_eff, 1.0), float(n_used))
    dof = min(n_eff - k, n_used / _kernel_weight_energy(flat, n_used))
    t_crit = float(stats.t.ppf(0.5 + CONFIDENCE / 2, max(dof, 1.0)))
    ci = (q - t_crit * stderr, q + t_crit * stderr)
    if stderr == 0.0 or abs(q) / stderr < MIN_Q_T_STATISTIC:
        raise DesignError(
            f"Q not identifiable: estimate {q:.3g} V s/m with standard error {stderr:.3g} "
            f"(|Q|/SE below {MIN_Q_T_STATISTIC:g}); move the magnet more"
        )
    offset_se: float | None = None
    if fit_offset:
        # Offset = mean(v) - Q mean(dz/dt): HAC of the voltage residual mean,
        # plus the slope's share; the two are nearly uncorrelated because the
        # mean velocity of hand motion is close to zero.
        lrv_mean = float(_hac_long_run(resid[:, None], flat)[0, 0]) / n_used**2
        offset_se = math.sqrt(max(lrv_mean, 0.0) + (stderr * float(velocity.mean())) ** 2)

    y_c = v_used - v_used.mean() if fit_offset else v_used
    ss_tot = float(y_c @ y_c)
    r_squared = 1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else 0.0
    residual_rms = math.sqrt(float(np.mean(resid**2)))

    warnings: list[str] = []
    # Residuals on d2z/dt2: a lag tau gives v = Q dz/dt - Q tau d2z/dt2.
    A = np.column_stack([accel, np.ones(n_used)])
    b_acc, _, cov_acc, _ = _hac_ols(A, resid, flat)
    acc_se = math.sqrt(max(float(cov_acc[0, 0]), 0.0))
    lag_z = float(b_acc[0]) / acc_se if acc_se > 0 else 0.0
    lag = -float(b_acc[0]) / q
    if abs(lag_z) > STRUCTURE_Z_THRESHOLD:
        warnings.append(
            f"residuals correlate with d2z/dt2 (z = {lag_z:.1f}): voltage lags velocity by about "
            f"{lag * 1e3:.3g} ms (a filter or a time misalignment); Q and its interval are biased"
        )
    decimated = resid[::window]
    dw: float | None = None
    if decimated.size >= MIN_DECIMATED_SAMPLES:
        dw = float(np.sum(np.diff(decimated) ** 2) / np.sum(decimated**2))
        # Under white residuals DW ~ N(2, 4/m) for m samples.
        dw_z = (2.0 - dw) * math.sqrt(decimated.size) / 2.0
        if abs(dw_z) > STRUCTURE_Z_THRESHOLD:
            warnings.append(
                f"residuals are autocorrelated beyond the filter window (Durbin-Watson {dw:.2f} "
                f"on every {window}th sample, z = {dw_z:.1f}): unmodelled dynamics, drift or nonlinearity; "
                "the interval may be too narrow"
            )
    gain_error = _filter_gain_error(velocity, sigma_z, window, polyorder, dt)
    if abs(gain_error) * abs(q) > MAX_FILTER_BIAS_SHARE * stderr:
        warnings.append(
            f"the derivative filter under-reads this motion by {-gain_error:.2e} (relative), "
            f"comparable to the standard error; use a shorter window"
        )

    return QFit(
        Q=q,
        stderr=stderr,
        ci95=ci,
        offset=offset,
        offset_stderr=offset_se,
        r_squared=r_squared,
        residual_rms=residual_rms,
        n_samples=n_samples,
        n_used=n_used,
        n_effective=n_eff,
        sample_rate=sample_rate,
        window=window,
        polyorder=polyorder,
        position_noise=sigma_z,
        eiv_attenuation=attenuation,
        filter_gain_error=gain_error,
        durbin_watson=dw,
        lag=lag,
        lag_z=lag_z,
        warnings=tuple(warnings),
        time=t_used,
        velocity=velocity,
        voltage=v_used,
        residuals=resid,
    )
