"""The metrics on signals whose answers are known in closed form."""

import math

import numpy as np
import pytest

from cosim.paper.metrics import (CONVERGENCE_BAND, RMSE_WINDOW, convergence_time,
                                 estimation_variance_ratio, final_value, last_switch, peak, rmse)

DT = 0.005
TIME = np.arange(1001) * DT                    # 0 ... 5 s on the plant's grid


def test_rmse_of_a_sine_over_whole_periods_is_amplitude_over_sqrt2():
    # 2-4 s holds 401 samples; a 5 Hz sine has whole periods there, and its samples at
    # both window ends are 0, so the discrete mean of sin^2 is exactly 1/2 * 400/401.
    z = 3e-5 * np.sin(2 * np.pi * 5 * TIME)
    assert rmse(TIME, z) == pytest.approx(3e-5 * math.sqrt(0.5 * 400 / 401), rel=1e-12)


def test_rmse_of_a_constant_plus_sine_adds_in_quadrature():
    z = 2e-5 + 1e-5 * np.sin(2 * np.pi * 5 * TIME)
    expected = math.sqrt(2e-5 ** 2 + 1e-5 ** 2 * 0.5 * 400 / 401)
    assert rmse(TIME, z) == pytest.approx(expected, rel=1e-12)


def test_rmse_counts_only_the_window_and_both_its_ends():
    z = np.zeros_like(TIME)
    z[(TIME > 1.9) & (TIME < 2.0 - 1e-6)] = 1.0           # just before: ignored
    z[TIME > 4.0 + 1e-6] = 1.0                             # just after: ignored
    assert rmse(TIME, z) == 0.0
    z = np.zeros_like(TIME)
    k2, k4 = 400, 800                                       # t = 2 s and t = 4 s exactly
    z[k2] = z[k4] = 1.0
    assert rmse(TIME, z) == pytest.approx(math.sqrt(2 / 401), rel=1e-12)
    assert rmse(TIME, z, window=(2.0, 2.0)) == 1.0


def test_rmse_window_default_is_the_papers():
    assert RMSE_WINDOW == (2.0, 4.0)
    with pytest.raises(ValueError, match="no samples in the RMSE window"):
        rmse(TIME[:100], np.zeros(100))


def decay(amplitude, tau, after=1.0):
    """``amplitude * exp(-(t - after) / tau)`` from ``after`` on, 0 before."""
    return np.where(TIME >= after - 1e-12, amplitude * np.exp(-(TIME - after) / tau), 0.0)


def test_convergence_time_of_an_exponential_decay_is_the_first_sample_inside():
    a, tau = 2e-3, 0.1
    crossing = tau * math.log(a / CONVERGENCE_BAND)        # |z| = band at 1 s + 0.2996 s
    expected = math.ceil(crossing / DT - 1e-9) * DT        # first grid sample past it
    assert expected == pytest.approx(0.3)
    assert convergence_time(TIME, decay(a, tau), 1.0) == pytest.approx(expected, abs=1e-12)


def test_convergence_time_exact_sample_and_band_edge():
    z = np.full_like(TIME, 5e-5)
    k = 300                                                # t = 1.5 s
    z[k] = CONVERGENCE_BAND                                # |z| == band is outside
    assert convergence_time(TIME, z, 1.0) == pytest.approx(TIME[k + 1] - 1.0, abs=1e-12)
    z[k] = -CONVERGENCE_BAND                               # sign does not matter
    assert convergence_time(TIME, z, 1.0) == pytest.approx(0.505, abs=1e-12)
    z[k] = np.nextafter(CONVERGENCE_BAND, 0)               # just inside: never left
    assert convergence_time(TIME, z, 1.0) == 0.0


def test_convergence_time_counts_the_last_exit_not_the_first_entry():
    z = decay(2e-3, 0.1)
    z[500:520] = 3e-4                                      # leaves the band at 2.5 s for 0.1 s
    assert convergence_time(TIME, z, 1.0) == pytest.approx(TIME[520] - 1.0, abs=1e-12)


def test_convergence_time_never_settles_is_nan():
    z = 1e-4 + decay(2e-3, 0.1)                            # parks on the band edge
    assert math.isnan(convergence_time(TIME, z, 1.0))
    z = decay(2e-3, 0.1)
    z[-1] = 2e-4                                           # outside at the very last sample
    assert math.isnan(convergence_time(TIME, z, 1.0))
    z[-1] = 0.0
    z[-2] = 2e-4                                           # inside only at the last sample
    assert convergence_time(TIME, z, 1.0) == pytest.approx(TIME[-1] - 1.0, abs=1e-12)


def test_convergence_time_ignores_samples_before_after():
    z = np.zeros_like(TIME)
    z[:200] = 1.0                                          # outside up to t = 0.995 s
    assert convergence_time(TIME, z, 1.0) == 0.0
    assert convergence_time(TIME, z, 0.995) == pytest.approx(0.005, abs=1e-12)
    # "after" is a sample time computed another way: rounding does not drop the sample.
    z[200] = 1.0
    assert convergence_time(TIME, z, 0.1 * 10) == pytest.approx(0.005, abs=1e-12)


def test_convergence_time_bad_input_names_what_is_wrong():
    with pytest.raises(ValueError, match="after = 6.0 s is outside the run"):
        convergence_time(TIME, np.zeros_like(TIME), 6.0)
    with pytest.raises(ValueError, match="band = 0"):
        convergence_time(TIME, np.zeros_like(TIME), 1.0, band=0)
    with pytest.raises(ValueError, match="equal length"):
        convergence_time(TIME, np.zeros(5), 1.0)


def test_peak_and_final_value():
    z = decay(-2.7e-3, 0.2) + 1e-5
    assert peak(z) == pytest.approx(2.7e-3 - 1e-5, rel=1e-12)   # the largest |z|, negative
    assert final_value(z) == pytest.approx(-2.7e-3 * math.exp(-4 / 0.2) + 1e-5, rel=1e-12)
    with pytest.raises(ValueError, match="empty"):
        peak([])


def test_estimation_variance_ratio_of_a_scaled_error_is_the_scale_squared():
    rng = np.random.default_rng(1)
    truth = np.sin(TIME)
    noise = rng.normal(0, 0.3, TIME.size)
    measurement = truth + noise
    assert estimation_variance_ratio(truth, truth + 0.25 * noise, measurement) == \
        pytest.approx(0.0625, rel=1e-12)
    # A constant bias of the estimate is not variance.
    assert estimation_variance_ratio(truth, truth + 0.5 * noise + 7.0, measurement) == \
        pytest.approx(0.25, rel=1e-12)


def test_estimation_variance_ratio_refuses_a_noiseless_measurement():
    with pytest.raises(ValueError, match="zero error variance"):
        estimation_variance_ratio(np.zeros(10), np.ones(10), np.full(10, 2.0))
    with pytest.raises(ValueError, match="one shape"):
        estimation_variance_ratio(TIME, TIME, TIME[:-1])


def test_last_switch():
    u = np.zeros_like(TIME)
    assert last_switch(TIME, u) is None
    u[200:204] = 2.7e-4                                    # on at 1.0 s, off at 1.02 s
    assert last_switch(TIME, u) == pytest.approx(1.02, abs=1e-12)
    u[204:] = -2.57e-4                                     # G1+ straight to G1- and stays
    assert last_switch(TIME, u) == pytest.approx(1.02, abs=1e-12)
    u[-1] = 0.0
    assert last_switch(TIME, u) == pytest.approx(TIME[-1], abs=1e-12)
