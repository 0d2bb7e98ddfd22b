"""Reliability of the study check, round 3: physically impossible vehicles, geometry that cannot
exist and store paths that cannot be right are refused in one line before anything is written;
legal values outside the range the model is meant for give one warning line."""

import math

import pytest

from railsweep.kernels.simulation import prepare
from railsweep.pipeline.execute import plan
from railsweep.pipeline.cli import main
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.build import build
from railsweep.pipeline.study import load_study

from conftest import TINY_STUDY

WHEEL_RADIUS = 0.43   # [m] the quarter bogie preset's (the flat rule below depends on it)

# a two-DOF sprung mass on a wheel (body 5 t over a 1 t wheel, 1 MN/m, 20 kN s/m)
MATRICES = """[model.vehicle]
type = "matrices"
mass = {mass}
damping = {damping}
stiffness = {stiffness}
gravity_load = {gravity}
wheel_dofs = {dofs}
wheel_offsets = {offsets}
{extra}
"""
GOOD = dict(mass="[[5000.0, 0.0], [0.0, 1000.0]]",
            damping="[[2e4, -2e4], [-2e4, 2e4]]",
            stiffness="[[1e6, -1e6], [-1e6, 1e6]]",
            gravity="[49050.0, 9810.0]", dofs="[1]", offsets="[0.0]", extra="")


def vehicle_study(**changes) -> str:
    table = MATRICES.format(**{**GOOD, **changes})
    return TINY_STUDY.replace('[model.vehicle]\npreset = "quarter_bogie"\n', table)


def with_section(text: str) -> str:
    return TINY_STUDY.replace("[axes]", text + "\n[axes]")


def swept(text: str, axis: str) -> str:
    return text.replace("speed_kmh = [160, 320]", f"speed_kmh = [160, 320]\n{axis}")


# a Sobol study over the sinusoid's wavelength, 0.1-1 m at 20 mm: the shortest samples reach a
# slope 2 pi 0.02 / 0.1 = 1.26
SOBOL_WAVELENGTH = """[sensitivity]
n = 4
[sensitivity.parameters."irregularity.sinusoid.wavelength_m"]
distribution = "uniform"
lower = 0.1
upper = 1.0

"""


IMPOSSIBLE = {   # study text, words of the one-line error (the rule broken)
    "negative_mass": (vehicle_study(mass="[[-5000.0, 0.0], [0.0, 1000.0]]"),
                      "vehicle.mass must be positive definite"),
    "zero_mass": (vehicle_study(mass="[[0.0, 0.0], [0.0, 0.0]]"),
                  "vehicle.mass must be positive definite"),
    "indefinite_mass": (vehicle_study(mass="[[1000.0, 3000.0], [3000.0, 1000.0]]"),
                        "vehicle.mass must be positive definite (every DOF carries mass or "
                        "inertia); its smallest eigenvalue is -2000"),
    "negative_damping": (vehicle_study(damping="[[-2e4, 2e4], [2e4, -2e4]]"),
                         "vehicle.damping must be positive semi-definite"),
    "negative_stiffness": (vehicle_study(stiffness="[[-1e6, 1e6], [1e6, -1e6]]"),
                           "vehicle.stiffness must be positive semi-definite"),
    "two_wheels_on_one_dof": (vehicle_study(dofs="[1, 1]", offsets="[0.0, 2.5]"),
                              "vehicle.wheel_dofs must be distinct"),
    "negative_unsprung_mass": (vehicle_study(extra="unsprung_mass = [-10.0]"),
                               "vehicle.unsprung_mass must be one value >= 0 kg per wheel"),
    "wheel_loads_not_those_of_gravity": (
        vehicle_study(extra="wheel_loads = [1000.0]"),
        "vehicle.wheel_loads [1000.0] N are not the static wheel loads of gravity_load "
        "[58860.0] N"),
    "gravity_load_upward": (vehicle_study(gravity="[-49050.0, -9810.0]"),
                            "gravity_load points upward"),
    "gravity_load_upward_with_loads": (
        vehicle_study(gravity="[-49050.0, -9810.0]", extra="wheel_loads = [58860.0]"),
        "vehicle.gravity_load points upward"),
    "vehicle_a_million_metres_long": (
        vehicle_study(mass="[[1000.0, 0.0], [0.0, 1000.0]]", gravity="[9810.0, 9810.0]",
                      dofs="[0, 1]", offsets="[0.0, 1e6]",
                      damping="[[0.0, 0.0], [0.0, 0.0]]", stiffness="[[0.0, 0.0], [0.0, 0.0]]"),
        "model.vehicle: 1e+06 m from the first to the last wheel; accepted: at most 5000 m"),
    # a 0.05 m chord flat on a 0.43 m wheel is R - sqrt(R^2 - 0.025^2) = 0.73 mm deep
    "haversine_flat_deeper_than_its_chord": (
        with_section('[model.wheel_flat]\nwheel = 0\nlength_m = 0.05\nkind = "haversine"\n'
                     'depth_m = 0.001\n'),
        f"model.wheel_flat.depth_m: 0.001 m is deeper than the chord of a 0.05 m flat on a "
        f"wheel of radius {WHEEL_RADIUS:g} m allows (R - sqrt(R^2 - (L/2)^2) = "
        f"{WHEEL_RADIUS - math.sqrt(WHEEL_RADIUS ** 2 - 0.025 ** 2):.4g} m)"),
    "sinusoid_100_mm_at_0.01_m": (
        with_section("[model.irregularity.sinusoid]\namplitude_mm = 100.0\nwavelength_m = 0.01\n"),
        f"slope 2 pi a / lambda = {2 * math.pi * 0.1 / 0.01:.3g}; accepted: at most 1"),
    # 0.5 mm at 0.05 m: trough curvature a (2 pi / lambda)^2 = 7.9 1/m > 1/R = 2.3 1/m
    "sinusoid_troughs_tighter_than_the_wheel": (
        with_section("[model.irregularity.sinusoid]\namplitude_mm = 0.5\nwavelength_m = 0.05\n"),
        f"{0.5e-3 * (2 * math.pi / 0.05) ** 2:.3g} 1/m, more than the wheel's 1/R = "
        f"{1 / WHEEL_RADIUS:.3g} 1/m: the wheel cannot reach them"),
    "dipped_joint_200_mrad": (
        with_section("[model.irregularity.dipped_joint]\ntotal_angle_mrad = 200.0\n"
                     "length_m = 1.0\nposition_m = 1.0\n"),
        "model.irregularity.dipped_joint.total_angle_mrad: 200 is outside (0, 100] mrad"),
    "joint_step_50_mm_over_0.1_mm": (
        with_section("[model.irregularity.joint_step]\nheight_mm = 50.0\nposition_m = 1.0\n"
                     "ramp_m = 0.0001\n"),
        f"a 50 mm step over a 0.0001 m ramp has slope {0.05 / 1e-4:.3g}; accepted: at most 1"),
    # the rules hold at the swept and sampled values too, not only at the file's
    "sinusoid_amplitude_axis_reaching_a_wall": (
        swept(with_section("[model.irregularity.sinusoid]\namplitude_mm = 1.0\n"
                           "wavelength_m = 0.5\n"),
              '"irregularity.sinusoid.amplitude_mm" = [1.0, 100.0]'),
        f'axes."irregularity.sinusoid.amplitude_mm" = 100: model.irregularity.sinusoid: '
        f"amplitude 100 mm at wavelength 0.5 m has slope 2 pi a / lambda = "
        f"{2 * math.pi * 0.1 / 0.5:.3g}; accepted: at most 1"),
    "joint_step_ramp_axis_reaching_a_wall": (
        swept(with_section("[model.irregularity.joint_step]\nheight_mm = 5.0\n"
                           "position_m = 1.0\nramp_m = 0.5\n"),
              '"irregularity.joint_step.ramp_m" = [0.5, 0.002]'),
        f'axes."irregularity.joint_step.ramp_m" = 0.002: model.irregularity.joint_step: a 5 mm '
        f"step over a 0.002 m ramp has slope {5e-3 / 0.002:.3g}; accepted: at most 1"),
    "sinusoid_wavelength_sampled_into_a_wall": (
        with_section("[model.irregularity.sinusoid]\namplitude_mm = 20.0\n"
                     "wavelength_m = 1.0\n").replace("[outputs]", SOBOL_WAVELENGTH + "[outputs]"),
        'sensitivity.parameters."irregularity.sinusoid.wavelength_m" (sampled) = '),
    "no_boundary_and_no_run_in": (
        TINY_STUDY.replace("run_in = 3.0\nboundary = 3.0", "run_in = 0.0\nboundary = 0.0"),
        "model.boundary: 0 m with model.run_in = 0 m"),
    "speed_list_of_100000_values": (
        TINY_STUDY.replace("speed_kmh = [160, 320]", "speed_kmh = [" + ", ".join(
            f"{100 + i * 0.004:.3f}" for i in range(100_000)) + "]"),
        "axes.speed_kmh: 100000 values is outside [1, 10000]"),
    "moving_window_on_hanging_sleepers": (
        with_section("[model.irregularity.hanging_sleepers]\nposition_m = 1.0\ncount = 1\n"
                     "factor = 0.1\n").replace("boundary = 3.0",
                                               'boundary = 3.0\nmoving_window = "auto"'),
        "model.moving_window: needs a uniform track; model.irregularity.hanging_sleepers"),
    "moving_window_on_a_transition_axis": (
        TINY_STUDY.replace("boundary = 3.0", 'boundary = 3.0\nmoving_window = "auto"').replace(
            'layers = ["ballast_stiffness", "subgrade_stiffness"]',
            'layers = ["ballast_stiffness", "subgrade_stiffness"]\nmode = "transition"\n'
            'position_m = 2.0'),
        "model.moving_window: needs a uniform track; axes.stiffness_ratio makes a stiffness "
        "transition"),
}


def _refused(tmp_path, capsys, name: str, text: str) -> str:
    path = tmp_path / f"{name}.toml"
    store_path = tmp_path / f"{name}.zarr"
    path.write_text(text.format(store=store_path.as_posix(), batch_size=8))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name], "something was written"
    return err


@pytest.mark.parametrize("case", sorted(IMPOSSIBLE))
def test_impossible_model__refused_in_one_line_with_the_rule_before_anything_is_written(
        case, tmp_path, capsys):
    text, words = IMPOSSIBLE[case]
    err = _refused(tmp_path, capsys, case, text)
    assert words in err, err


def test_matrices_vehicle__a_physical_one_is_accepted(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(vehicle_study().format(store=(tmp_path / "good.zarr").as_posix(),
                                           batch_size=8))
    _, warnings = plan.load(path)
    assert warnings == []


IMPLAUSIBLE = {   # legal but outside what the model is meant for: one warning line
    "dipped_joint_60_mrad": (
        with_section("[model.irregularity.dipped_joint]\ntotal_angle_mrad = 60.0\n"
                     "length_m = 1.0\nposition_m = 1.0\n"),
        "60 mrad is beyond the dips measured at rail joints"),
    "sleeper_spacing_5_m": (
        TINY_STUDY.replace('preset = "ballasted_uic60"',
                           'preset = "ballasted_uic60"\nsleeper_spacing = 5.0'),
        "model.track.sleeper_spacing: 5 m is above 1 m"),
    "hertz_constant_1e14": (
        TINY_STUDY.replace("boundary = 3.0", "boundary = 3.0\nhertz_constant = 1e14"),
        "model.hertz_constant: 1e+14 N/m^1.5 is outside [1e+10, 1e+12]"),
    "sinusoid_amplitude_axis_steep": (
        swept(with_section("[model.irregularity.sinusoid]\namplitude_mm = 1.0\n"
                           "wavelength_m = 2.0\n"),
              '"irregularity.sinusoid.amplitude_mm" = [1.0, 80.0]'),
        f'axes."irregularity.sinusoid.amplitude_mm" = 80: model.irregularity.sinusoid: slope '
        f"{2 * math.pi * 0.08 / 2.0:.3g} is steep"),
    "joint_step_2_mm_over_5_mm": (
        with_section("[model.irregularity.joint_step]\nheight_mm = 2.0\nposition_m = 1.0\n"
                     "ramp_m = 0.005\n"),
        f"slope {2e-3 / 5e-3:.3g} of the ramp is steep"),
}


@pytest.mark.parametrize("case", sorted(IMPLAUSIBLE))
def test_implausible_model__accepted_with_one_warning_line(case, tmp_path):
    text, words = IMPLAUSIBLE[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text.format(store=(tmp_path / f"{case}.zarr").as_posix(), batch_size=8))
    _, warnings = plan.load(path)
    assert len(warnings) == 1 and words in warnings[0], warnings


@pytest.mark.parametrize("where", ["study_file", "inside_a_store", "proc", "dev"])
def test_store_path_that_cannot_be_right__refused_in_one_line(where, tmp_path, capsys):
    path = tmp_path / "paths.toml"
    outer = tmp_path / "outer.zarr"
    if where == "inside_a_store":
        outer.mkdir()
        (outer / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group", '
                                         '"attributes": {"study_hash": "0"}}')
    target = {"study_file": path, "inside_a_store": outer / "inner.zarr",
              "proc": "/proc/railsweep.zarr", "dev": "/dev/shm/railsweep.zarr"}[where]
    path.write_text(TINY_STUDY.format(store=str(target), batch_size=8))
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outputs.store" in err, err
    assert {"study_file": "is the study file itself",
            "inside_a_store": f"is inside the railsweep store {outer}",
            "proc": "is under /proc", "dev": "is under /dev"}[where] in err, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_speed_600_kmh__accepted_by_the_check_and_by_the_kernel(tmp_path):
    """Before: 600 km/h passed the study check, then 600 * (1 / 3.6) m/s > 600 / 3.6 m/s made
    the kernel refuse every run (a store of failures, exit 0)."""
    path = tmp_path / "fast.toml"
    path.write_text(TINY_STUDY.replace("speed_kmh = [160, 320]", "speed_kmh = [600]").format(
        store=(tmp_path / "fast.zarr").as_posix(), batch_size=8))
    study = load_study(path)
    space = RunSpace(study)
    track, vehicle, kwargs = build(study, space.point((0,) * len(space.shape)))
    options = dict(kwargs)
    assert options["speed"] > 600 / 3.6        # the float boundary of the issue
    prepare(track, vehicle, options.pop("speed"), **options)
