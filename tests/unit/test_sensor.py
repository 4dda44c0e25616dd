"""Force-sensor noise model of section 4.4.1 (sensor.py).

Raw noise: N(0.0129, 0.0076^2) N. The quantization step 0.012 N is 1.6 sigma, so the
quantized reading is a discrete distribution on the 0.012 grid whose std is *not* 0.0076
(Sheppard: sqrt(0.0076^2 + 0.012^2/12) ~ 0.00835). The tests therefore check

* the unquantized stream (quantization = 0) against the mean and std directly, and
* the quantized stream against the exact moments/probabilities of the rounded Gaussian,
  computed here from the normal CDF, plus the grid property.

Tolerances are 5 standard errors of the estimate for N = 100 000 samples (about 0.2 % of
the mean, 0.2 % of the std), so a wrong mean, a variance instead of a std, or a missing
variance_scale (41 % off) fails by far.
"""
import math

import numpy as np
import pytest

from telerehab_plant.sensor import NoisySensor, SensorNoise

N = 100_000
MEAN, STD, QUANT = 0.0129, 0.0076, 0.012


def phi(x):
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def rounded_gaussian(mu, sigma, step, kmin=-40, kmax=40):
    """Probabilities of round(X/step) = k for X ~ N(mu, sigma^2)."""
    ks = np.arange(kmin, kmax + 1)
    p = np.array([phi(((k + 0.5) * step - mu) / sigma) - phi(((k - 0.5) * step - mu) / sigma)
                  for k in ks])
    return ks, p


def sample(noise, true_value=0.0, n=N, seed=12345):
    sensor = NoisySensor(noise, np.random.default_rng(seed))
    return sensor.measure(np.full(n, true_value))


def test_defaults_are_section_4_4_1():
    n = SensorNoise()
    assert (n.mean, n.std, n.quantization, n.variance_scale, n.enabled) == \
        (0.0129, 0.0076, 0.012, 1.0, True)


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_unquantized_statistics(scale):
    x = sample(SensorNoise(quantization=0.0, variance_scale=scale))
    sigma = STD * math.sqrt(scale)
    se_mean, se_std = sigma / math.sqrt(N), sigma / math.sqrt(2 * N)
    assert abs(x.mean() - MEAN) < 5 * se_mean
    assert abs(x.std() - sigma) < 5 * se_std
    # Gaussian shape: 68.3 % within one sigma (binomial SE 0.15 %)
    inside = np.mean(np.abs(x - MEAN) < sigma)
    assert abs(inside - 0.6827) < 5 * math.sqrt(0.6827 * 0.3173 / N)


def test_variance_scale_doubles_the_variance():
    a = sample(SensorNoise(quantization=0.0), seed=1)
    b = sample(SensorNoise(quantization=0.0, variance_scale=2.0), seed=2)
    assert b.var() / a.var() == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("scale", [1.0, 2.0])
@pytest.mark.parametrize("true_value", [0.0, 0.006, 0.5])
def test_quantized_statistics_match_rounded_gaussian(scale, true_value):
    sigma = STD * math.sqrt(scale)
    x = sample(SensorNoise(variance_scale=scale), true_value=true_value)
    counts = np.round(x / QUANT)
    # every reading is an integer number of counts
    np.testing.assert_allclose(x / QUANT, counts, rtol=0, atol=1e-9)
    ks, p = rounded_gaussian(true_value + MEAN, sigma, QUANT, kmin=-100, kmax=200)
    mean_q = QUANT * np.sum(ks * p)
    std_q = QUANT * math.sqrt(np.sum(ks**2 * p) - (mean_q / QUANT) ** 2)
    if scale == 1.0 and true_value == 0.0:
        # honest expectation: the quantized std is ~10 % above the raw 0.0076
        assert std_q == pytest.approx(math.sqrt(STD**2 + QUANT**2 / 12), rel=2e-3)
        assert std_q > 1.05 * STD
    assert abs(x.mean() - mean_q) < 5 * std_q / math.sqrt(N)
    assert abs(x.std() - std_q) < 5 * std_q / math.sqrt(2 * N)
    # the histogram on the grid: each count's frequency within 5 binomial SEs
    for k, pk in zip(ks, p):
        if pk < 1e-4:
            continue
        freq = np.mean(counts == k)
        assert abs(freq - pk) < 5 * math.sqrt(pk * (1 - pk) / N) + 1e-5, (k, freq, pk)


def test_quantized_default_mean_is_the_bias():
    # rounding a Gaussian this wide is nearly unbiased (bias ~1e-6 N): the quantized mean
    # stays 0.0129 within 1 % (= 5 standard errors)
    x = sample(SensorNoise())
    assert x.mean() == pytest.approx(MEAN, rel=0.01)
    assert set(np.unique(np.round(x / QUANT)).astype(int)) >= {-1, 0, 1, 2, 3}


def test_disabled_noise_returns_true_value():
    sensor = NoisySensor(SensorNoise(enabled=False), np.random.default_rng(0))
    true = np.array([0.1234567, -2.5, 0.0])
    out = sensor.measure(true)
    np.testing.assert_array_equal(out, true)
    out[0] = 99.0
    assert true[0] == 0.1234567          # a copy, not the caller's array


def test_same_seed_same_sequence():
    a = NoisySensor(SensorNoise(), np.random.default_rng(7))
    b = NoisySensor(SensorNoise(), np.random.default_rng(7))
    c = NoisySensor(SensorNoise(), np.random.default_rng(8))
    true = np.array([0.3, -0.1])
    seq_a = np.array([a.measure(true) for _ in range(200)])
    seq_b = np.array([b.measure(true) for _ in range(200)])
    seq_c = np.array([c.measure(true) for _ in range(200)])
    np.testing.assert_array_equal(seq_a, seq_b)
    assert not np.array_equal(seq_a, seq_c)


def test_shape_is_preserved_and_elements_independent():
    sensor = NoisySensor(SensorNoise(quantization=0.0), np.random.default_rng(3))
    out = np.array([sensor.measure(np.zeros(2)) for _ in range(20000)])
    assert out.shape == (20000, 2)
    corr = np.corrcoef(out.T)[0, 1]
    assert abs(corr) < 5 / math.sqrt(20000)
