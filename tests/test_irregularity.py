"""Tests for railsweep.kernels.irregularity: PSD library, sampling, defects, psdcheck CLI."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from railsweep.kernels import irregularity as ir
from railsweep.kernels import presets
from railsweep.kernels.track import assemble

TWO_PI = 2 * math.pi


# -- reference formulas written out here, independent of the module --------------------------

def fra_reference(omega, roughness_cm2):
    k, cutoff = 0.25, 0.8245
    return k * roughness_cm2 * 1e-4 * cutoff**2 / (omega**2 * (omega**2 + cutoff**2))


def german_reference(omega, roughness):
    cutoff, corner = 0.8246, 0.0206
    return roughness * cutoff**2 / ((omega**2 + corner**2) * (omega**2 + cutoff**2))


def chinese_reference(omega):
    f = omega / TWO_PI
    if f < 0.0187:
        a, n = 1.0544e-5, 3.3891
    elif f < 0.0474:
        a, n = 3.5588e-3, 1.9271
    elif f < 0.1533:
        a, n = 1.9784e-2, 1.3643
    else:
        a, n = 3.9488e-4, 3.4516
    return a / f**n * 1e-6 / TWO_PI     # mm^2/(1/m) -> m^2/(1/m) -> m^2/(rad/m)


FRA_ROUGHNESS_CM2 = [1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339]

REFERENCE = {f"fra{i + 1}": (lambda w, a=a: fra_reference(w, a))
             for i, a in enumerate(FRA_ROUGHNESS_CM2)}
REFERENCE["german_low"] = lambda w: german_reference(w, 4.032e-7)
REFERENCE["german_high"] = lambda w: german_reference(w, 1.080e-6)
REFERENCE["chinese_hsr"] = chinese_reference


def reference_sigma(density, band):
    """sqrt(int S dOmega) over the band by adaptive quadrature (split at the HSR breakpoints)."""
    low, high = TWO_PI / band[1], TWO_PI / band[0]
    points = [TWO_PI * f for f in (0.0187, 0.0474, 0.1533) if low < TWO_PI * f < high]
    variance, _ = scipy.integrate.quad(density, low, high, points=points or None, limit=400,
                                       epsrel=1e-10)
    return math.sqrt(variance)


def table_psd():
    """A user table made from german_high at 60 wavelengths 1 - 300 m."""
    wavelength = np.geomspace(1.0, 300.0, 60)
    return ir.psd_from_table((wavelength, REFERENCE["german_high"](TWO_PI / wavelength)))


# -- PSD formulas ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_library_psd__matches_formula_written_out(name):
    spectrum = ir.psd(name)
    omega = np.array([0.05, 0.2, 0.6, 1.3, 2.5])
    expected = np.array([REFERENCE[name](w) for w in omega])
    np.testing.assert_allclose(spectrum(omega), expected, rtol=1e-12)
    assert spectrum.units == "m^2/(rad/m)"
    assert spectrum.source


def test_chinese_hsr_at_f_0p1__matches_hand_conversion():
    # f = 0.1 1/m lies in the third segment (0.0474 <= f < 0.1533): S_f = 1.9784e-2 / 0.1^1.3643
    s_f_mm2 = 1.9784e-2 / 0.1**1.3643                  # [mm^2/(1/m)] = 0.4577...
    s_omega = s_f_mm2 * 1e-6 / (2 * math.pi)            # [m^2/(rad/m)]
    assert s_f_mm2 == pytest.approx(0.4577, rel=1e-3)
    assert float(ir.psd("chinese_hsr")(2 * math.pi * 0.1)) == pytest.approx(s_omega, rel=1e-12)


def test_fra4_at_cutoff__matches_hand_value():
    # at Omega = Omega_c: S = k A_v / (2 Omega_c^2) = 0.25 * 0.5376e-4 / (2 * 0.8245^2) m^2/(rad/m)
    by_hand = 0.25 * 0.5376e-4 / (2 * 0.8245**2)
    assert float(ir.psd("fra4")(0.8245)) == pytest.approx(by_hand, rel=1e-12)


def test_validity_bands__are_the_documented_wavelength_ranges():
    assert ir.psd("fra1").valid_wavelengths == pytest.approx((1.524, 304.8))
    assert ir.psd("chinese_hsr").valid_wavelengths == pytest.approx((2.0, 200.0))
    assert ir.psd("german_low").valid_wavelengths == pytest.approx((1.0, TWO_PI / 0.0206))


def test_unknown_psd_name__raises_naming_the_field():
    with pytest.raises(ValueError, match="irregularity.psd"):
        ir.psd("fra7")


def test_psd__survives_pickling_for_workers():
    for name in ir.PSD_NAMES:
        spectrum = ir.psd(name)
        copy = pickle.loads(pickle.dumps(spectrum))
        assert copy.name == name
        np.testing.assert_array_equal(copy([0.3, 1.0]), spectrum([0.3, 1.0]))


def test_psd_from_csv_table__interpolates_log_log_within_table_range(tmp_path):
    path = tmp_path / "measured.csv"
    path.write_text("wavelength_m,psd_m2_per_rad_per_m\n# a comment\n25,1e-6\n5,1e-8\n1,4e-10\n")
    spectrum = ir.psd_from_table(path)
    assert spectrum.name == "measured"
    assert spectrum.valid_wavelengths == pytest.approx((1.0, 25.0))
    np.testing.assert_allclose(spectrum(TWO_PI / np.array([25.0, 5.0, 1.0])), [1e-6, 1e-8, 4e-10],
                               rtol=1e-12)
    # midway in log Omega between the 25 m and 5 m nodes, log S is midway too
    omega_mid = math.sqrt((TWO_PI / 25) * (TWO_PI / 5))
    assert float(spectrum(omega_mid)) == pytest.approx(math.sqrt(1e-6 * 1e-8), rel=1e-12)
    by_omega = ir.psd_from_table(([0.5, 2.0], [1e-6, 1e-8]), column="omega")
    assert by_omega.valid_band == (0.5, 2.0)
    with pytest.raises(ValueError, match="irregularity.band"):
        ir.sample(spectrum, 100.0, 1, 0, band=(3.0, 30.0))


# -- sampling: variance, spectrum ------------------------------------------------------------

ALL_SPECTRA = sorted(REFERENCE) + ["table"]


def spectrum_and_reference(name):
    if name == "table":
        return table_psd(), REFERENCE["german_high"]
    return ir.psd(name), REFERENCE[name]


@pytest.mark.parametrize("band, length", [(ir.BAND_D1, 1000.0), (ir.BAND_D2, 1400.0)])
@pytest.mark.parametrize("name", ALL_SPECTRA)
def test_sampled_std__matches_band_integral(name, band, length):
    # records as long as the FFT period: the record variance is then the full spectral sum
    spectrum, density = spectrum_and_reference(name)
    profile = ir.sample(spectrum, length, seed=5, realisation=0, band=band)
    assert np.std(profile.values) == pytest.approx(reference_sigma(density, band), rel=0.02)


@pytest.mark.parametrize("name", ["fra3", "german_low", "chinese_hsr"])
def test_ensemble_std_of_short_records__matches_band_integral(name):
    spectrum, density = spectrum_and_reference(name)
    variances = [np.var(ir.sample(spectrum, 250.0, seed=9, realisation=i).values)
                 for i in range(200)]
    assert math.sqrt(np.mean(variances)) == pytest.approx(
        reference_sigma(density, ir.BAND_D1), rel=0.02)


@pytest.mark.parametrize("band", [ir.BAND_D1, ir.BAND_D2, (2.0, 200.0)])
@pytest.mark.parametrize("name", ALL_SPECTRA)
def test_band_std__matches_quadrature_of_formula(name, band):
    spectrum, density = spectrum_and_reference(name)
    expected = reference_sigma(density, band)
    rel = 1e-3 if name == "table" else 1e-8   # the table is a log-log interpolation of the formula
    assert ir.band_std(spectrum, band) == pytest.approx(expected, rel=rel)


@pytest.mark.parametrize("band, length", [(ir.BAND_D1, 1000.0), (ir.BAND_D2, 1500.0)])
@pytest.mark.parametrize("name", ["fra1", "fra6", "german_high", "chinese_hsr", "table"])
def test_welch_estimate__band_average_within_20_percent_of_target(name, band, length):
    spectrum, density = spectrum_and_reference(name)
    dx = 0.05
    profiles = [ir.sample(spectrum, length, seed=3, realisation=i, band=band, dx=dx)
                for i in range(12)]
    omega, estimate, target = ir.welch_check(profiles, dx, spectrum, band)
    assert omega.size >= 15
    rel = 5e-3 if name == "table" else 1e-12   # the table is a log-log interpolation
    np.testing.assert_allclose(target, [density(w) for w in omega], rtol=rel)
    assert np.mean(estimate) == pytest.approx(np.mean(target), rel=0.20)
    # the same estimate computed here: one-sided density per cycle/m divided by 2 pi
    nperseg = 2 ** math.ceil(math.log2(8 * band[1] / dx))
    frequency, s_f = scipy.signal.welch(np.stack([p.values for p in profiles]), fs=1 / dx,
                                        nperseg=nperseg)
    inside = (TWO_PI * frequency >= TWO_PI / band[1]) & (TWO_PI * frequency <= TWO_PI / band[0])
    np.testing.assert_allclose(estimate, s_f.mean(axis=0)[inside] / TWO_PI, rtol=1e-10)


def test_sample__equals_cosine_sum_of_the_spectral_representation():
    spectrum, band, dx, length, seed, realisation = ir.psd("fra5"), (3.0, 25.0), 0.05, 30.0, 4, 2
    profile = ir.sample(spectrum, length, seed, realisation, band=band, dx=dx, x0=12.0)
    n_record, n_period = ir.sampling_grid(length, band, dx)
    spacing = TWO_PI / (n_period * dx)
    k = np.arange(n_period // 2 + 1)
    omega = k * spacing
    lines = (omega >= TWO_PI / band[1]) & (omega <= TWO_PI / band[0])
    edges = np.concatenate([[TWO_PI / band[1]], (omega[lines][1:] + omega[lines][:-1]) / 2,
                            [TWO_PI / band[0]]])
    amplitude = np.sqrt(2 * fra_reference(omega[lines], 0.2095) * np.diff(edges))
    stream = np.random.SeedSequence(seed).spawn(realisation + 1)[realisation]
    phase = np.random.default_rng(stream).uniform(0, TWO_PI, size=k.size)[lines]
    x_local = dx * np.arange(n_record)
    expected = (amplitude[:, None] * np.cos(omega[lines][:, None] * x_local + phase[:, None])).sum(0)
    assert profile.x0 == 12.0 and profile.values.size == n_record == 601
    np.testing.assert_allclose(profile.values, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


# -- sampling: reproducibility ---------------------------------------------------------------

def profile_digest(seed, realisation):
    values = ir.sample(ir.psd("german_low"), 200.0, seed, realisation).values
    return hashlib.sha256(values.tobytes()).hexdigest()


_CHILD = """
import hashlib, json, sys
from railsweep.kernels import irregularity as ir
out = {}
for i in json.loads(sys.argv[1]):
    values = ir.sample(ir.psd("german_low"), 200.0, 11, i).values
    out[str(i)] = hashlib.sha256(values.tobytes()).hexdigest()
print(json.dumps(out))
"""


def test_same_seed_and_realisation__identical_bytes_in_any_process_and_order():
    order = [0, 3, 7]
    forward = {i: profile_digest(11, i) for i in order}
    backward = {i: profile_digest(11, i) for i in reversed(order)}
    child = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(order[::-1])],
                           capture_output=True, text=True, check=True)
    other_process = {int(i): digest for i, digest in json.loads(child.stdout).items()}
    assert forward == backward == other_process


def test_different_realisation_or_seed__different_profile():
    spectrum = ir.psd("fra4")
    base = ir.sample(spectrum, 100.0, 1, 0).values
    other_realisation = ir.sample(spectrum, 100.0, 1, 1).values
    other_seed = ir.sample(spectrum, 100.0, 2, 0).values
    assert not np.allclose(base, other_realisation)
    assert not np.allclose(base, other_seed)
    assert abs(np.corrcoef(base, other_realisation)[0, 1]) < 0.5


def test_target_std__rescales_to_exact_std_and_keeps_shape():
    spectrum = ir.psd("chinese_hsr")
    raw = ir.sample(spectrum, 300.0, 2, 4).values
    scaled = ir.sample(spectrum, 300.0, 2, 4, target_std=1.5e-3).values
    assert np.std(scaled) == pytest.approx(1.5e-3, rel=1e-12)
    np.testing.assert_allclose(scaled, raw * (1.5e-3 / np.std(raw)), rtol=1e-12)


def test_sample_grid__covers_length_with_step_dx():
    profile = ir.sample(ir.psd("fra4"), 123.4, 0, 0, dx=0.04, x0=-5.0)
    assert profile.dx == 0.04 and profile.x0 == -5.0
    assert profile.x[-1] >= -5.0 + 123.4 - 1e-9 and profile.x[-2] < -5.0 + 123.4


# -- sampling: input validation --------------------------------------------------------------

@pytest.mark.parametrize("name, band", [
    ("fra4", (25.0, 3.0)),          # lambda_min >= lambda_max
    ("fra4", (3.0, 3.0)),
    ("fra4", (-3.0, 25.0)),         # negative
    ("fra4", (0.0, 25.0)),
    ("fra4", (3.0, 400.0)),         # beyond 304.8 m
    ("chinese_hsr", (1.0, 25.0)),   # below 2 m
    ("german_low", (0.5, 25.0)),    # below 1 m
    ("fra4", (3.0,)),               # not a pair
])
def test_bad_band__raises_naming_irregularity_band(name, band):
    with pytest.raises(ValueError, match=r"irregularity\.band"):
        ir.sample(ir.psd(name), 100.0, 0, 0, band=band)
    with pytest.raises(ValueError, match=r"irregularity\.band"):
        ir.band_std(ir.psd(name), band)


def test_band_at_validity_edges__is_accepted():
    spectrum = ir.psd("chinese_hsr")
    profile = ir.sample(spectrum, 50.0, 0, 0, band=spectrum.valid_wavelengths, dx=0.25)
    assert profile.values.size == 201


@pytest.mark.parametrize("dx", [0.0, -0.05, 1.0, float("nan")])
def test_bad_dx__raises_naming_irregularity_dx(dx):
    with pytest.raises(ValueError, match=r"irregularity\.dx"):
        ir.sample(ir.psd("fra4"), 100.0, 0, 0, band=(3.0, 25.0), dx=dx)


@pytest.mark.parametrize("field, kwargs", [
    ("length", dict(length=0.0)),
    ("length", dict(length=-10.0)),
    ("seed", dict(seed=-1)),
    ("seed", dict(seed=1.5)),
    ("realisation", dict(realisation=-2)),
    ("realisation", dict(realisation=0.5)),
    ("target_std", dict(target_std=0.0)),
])
def test_bad_length_seed_realisation__raise_naming_the_field(field, kwargs):
    arguments = dict(psd=ir.psd("fra4"), length=100.0, seed=0, realisation=0)
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=rf"irregularity\.{field}"):
        ir.sample(**arguments)


# -- deterministic rail defects --------------------------------------------------------------

def test_dipped_joint__is_a_v_of_depth_alpha_half_length():
    dip_angle_total, length, position = 0.02, 2.0, 5.0     # 2 alpha = 20 mrad over 2 m
    alpha = dip_angle_total / 2
    profile = ir.dipped_joint(position, dip_angle_total, length, grid_length=10.0, dx=0.01)
    assert float(profile(position)) == pytest.approx(alpha * length / 2, rel=1e-12)   # 10 mm down
    for distance in (0.1, 0.5, 0.9):
        expected = alpha * (length / 2 - distance)
        assert float(profile(position - distance)) == pytest.approx(expected, rel=1e-9)
        assert float(profile(position + distance)) == pytest.approx(expected, rel=1e-9)
    outside = np.abs(profile.x - position) >= length / 2
    assert np.all(profile.values[outside] == 0.0)
    slope = np.diff(profile.values) / profile.dx
    assert slope.max() == pytest.approx(alpha) and slope.min() == pytest.approx(-alpha)


def test_joint_step__is_zero_before_and_height_after_position():
    profile = ir.joint_step(position=3.0, height=1e-3, grid_length=6.0, dx=0.01, x0=1.0)
    before, after = profile.x < 3.0 - 1e-9, profile.x >= 3.0 - 1e-9
    assert np.all(profile.values[before] == 0.0) and np.all(profile.values[after] == 1e-3)
    assert float(profile(3.0 - 0.005)) == pytest.approx(0.5e-3)   # one-interval linear ramp


def test_combine__sums_profiles_on_a_common_grid():
    joint = ir.dipped_joint(5.0, 0.02, 1.0, grid_length=10.0, dx=0.01)
    step = ir.joint_step(8.0, -2e-4, grid_length=12.0, dx=0.02, x0=-1.0)
    total = ir.combine(joint, step)
    assert total.dx == 0.01 and total.x0 == -1.0 and total.x[-1] >= 11.0 - 1e-9
    x = np.linspace(-1.0, 11.0, 777)
    np.testing.assert_allclose(total(x), joint(x) + step(x), atol=1e-15)


def test_defect_outside_grid__raises_naming_the_field():
    with pytest.raises(ValueError, match=r"irregularity\.position"):
        ir.dipped_joint(0.2, 0.02, 1.0, grid_length=10.0)
    with pytest.raises(ValueError, match=r"irregularity\.dip_angle_total"):
        ir.dipped_joint(5.0, -0.02, 1.0, grid_length=10.0)


# -- support defects ---------------------------------------------------------------------------

def sized_track():
    return presets.track("ballasted_uic60").sized_for(12.0)   # 21 supports, 0.6 m apart


def test_hanging_sleeper__changes_only_the_chosen_supports():
    track = sized_track()
    hung = ir.hanging_sleeper(track, [4, 10], factor=0.0)
    expected = track.layer("ballast_stiffness")
    expected[[4, 10]] *= 1e-6
    np.testing.assert_array_equal(hung.layer("ballast_stiffness"), expected)
    for name in ("pad_stiffness", "ballast_damping", "subgrade_stiffness", "sleeper_mass"):
        np.testing.assert_array_equal(hung.layer(name), track.layer(name))
    both = ir.hanging_sleeper(track, 7, factor=0.25,
                              layers=("ballast_stiffness", "ballast_damping"))
    for name in ("ballast_stiffness", "ballast_damping"):
        expected = track.layer(name)
        expected[7] *= 0.25
        np.testing.assert_array_equal(both.layer(name), expected)


def test_hanging_sleeper_with_factor_zero__keeps_the_track_stiffness_positive_definite():
    track = presets.track("freight_685", n_supports=8)
    stiffness = assemble(ir.hanging_sleeper(track, [3], factor=0.0)).stiffness.toarray()
    assert np.linalg.eigvalsh(stiffness).min() > 0


def test_support_defects_on_unsized_track__raise():
    with pytest.raises(ValueError, match="sized"):
        ir.hanging_sleeper(presets.track("ballasted_uic60"), [1])
    with pytest.raises(ValueError, match="sized"):
        ir.stiffness_transition(presets.track("ballasted_uic60"), 3.0, 2.0)
    with pytest.raises(ValueError, match=r"hanging_sleeper\.sleepers"):
        ir.hanging_sleeper(sized_track(), [21])


def test_stiffness_transition__scales_layers_beyond_position_with_linear_ramp():
    track = sized_track()
    x = track.support_positions()
    sudden = ir.stiffness_transition(track, position=6.0, ratio=4.0)
    for name in ("ballast_stiffness", "subgrade_stiffness"):
        np.testing.assert_allclose(sudden.layer(name),
                                   track.layer(name) * np.where(x > 6.0 + 1e-9, 4.0, 1.0))
    np.testing.assert_array_equal(sudden.layer("pad_stiffness"), track.layer("pad_stiffness"))
    ramped = ir.stiffness_transition(track, position=3.0, ratio=0.5, ramp_length=2.4,
                                     layers=("pad_stiffness",))
    factor = np.array([1.0 if xi <= 3.0 else 0.5 if xi >= 5.4 else 1 - 0.5 * (xi - 3.0) / 2.4
                       for xi in x])
    np.testing.assert_allclose(ramped.layer("pad_stiffness"), track.layer("pad_stiffness") * factor)
    assert ramped.layer("pad_stiffness")[6] == pytest.approx(100e6 * (1 - 0.5 * 0.6 / 2.4))


# -- psdcheck CLI ------------------------------------------------------------------------------

def cli_parser():
    from railsweep.pipeline.checks import irregularity as psdcheck
    parser = argparse.ArgumentParser(prog="railsweep")
    psdcheck.add_parser(parser.add_subparsers(dest="command"))
    return parser, psdcheck


def test_psdcheck_cli__writes_a_png_and_prints_sigmas(tmp_path, capsys):
    parser, psdcheck = cli_parser()
    out = tmp_path / "out.png"
    args = parser.parse_args(["irregularity", "--psd", "german_low", "--band", "3", "25",
                              "--plot", str(out), "--realisations", "3", "--length", "300"])
    assert psdcheck.run(args) == 0
    data = out.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "sigma sampled" in printed and "sigma target" in printed


def test_psdcheck_cli_bad_band__returns_2_with_message(capsys):
    parser, psdcheck = cli_parser()
    args = parser.parse_args(["irregularity", "--psd", "chinese_hsr", "--band", "1", "25"])
    assert psdcheck.run(args) == 2
    assert "irregularity.band" in capsys.readouterr().err
