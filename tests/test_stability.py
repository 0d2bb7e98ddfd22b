"""``railsweep stability`` (pipeline/stability.py): the printed critical speeds and frequencies are
those of the kernels' eigenvalue analyses, and bad inputs give one-line errors."""

import re

import pytest

from railsweep.kernels import lateral_run as lr
from railsweep.kernels import lateral_stability as st
from railsweep.kernels import lateral_vehicles as lv
from railsweep.kernels import presets
from railsweep.kernels import wheelset as ws
from railsweep.kernels.lateral_track import LateralTrack
from railsweep.pipeline.cli import main

LINE = re.compile(r"(rigid|flexible) track: critical speed ([0-9.]+) km/h, hunting frequency ([0-9.]+) Hz")


def _printed(capsys):
    out = capsys.readouterr().out
    return {kind: (float(speed), float(frequency)) for kind, speed, frequency in LINE.findall(out)}, out


def test_stability_bogie__prints_the_rigid_and_flexible_critical_speeds(capsys):
    assert main(["stability", "--vehicle", "bogie", "--conicity", "0.2", "--track", "flexible",
                 "--pad-lateral-stiffness-mn", "40"]) == 0
    printed, out = _printed(capsys)
    bogie = lv.benchmark_bogie(0.2)
    rigid, rigid_frequency = ws.critical_speed(bogie, 10 / 3.6, 1000 / 3.6)      # bogie.py's own matrices
    assert printed["rigid"][0] == pytest.approx(rigid * 3.6, abs=0.051)
    assert printed["rigid"][1] == pytest.approx(rigid_frequency, abs=0.0051)
    track = LateralTrack(rail=presets.UIC60, rails=2, n_supports=3, pad_lateral_stiffness=40e6)
    flexible, frequency = st.flexible_critical_speed(lr.bogie_vehicle(bogie), bogie.wheelset.axle_load, track,
                                                     0.6 * rigid, 1.2 * rigid)
    assert printed["flexible"][0] == pytest.approx(flexible * 3.6, abs=0.051)
    assert printed["flexible"][1] == pytest.approx(frequency, abs=0.0051)
    assert "lateral pads 40 MN/m" in out


def test_stability_wheelset__says_when_there_is_no_critical_speed_in_the_range(capsys):
    # the benchmark's wheelset on its stiff primary yaw suspension (62.8 MN m/rad) stays stable
    assert ws.least_damped(lv.benchmark_wheelset(0.2), 300 / 3.6).real < 0
    assert main(["stability", "--vehicle", "wheelset", "--conicity", "0.2", "--max-kmh", "300"]) == 0
    printed, out = _printed(capsys)
    assert printed == {}
    assert "rigid track: stable up to 300.0 km/h" in out


@pytest.mark.parametrize("args, expected", [
    (["--conicity", "1.5"], "--conicity must be in (0, 1)"),
    (["--conicity", "0.2", "--min-kmh", "500", "--max-kmh", "100"], "--min-kmh and --max-kmh"),
    (["--conicity", "0.2", "--axle-load-kn", "-3"], "--axle-load-kn must be > 0 kN"),
    (["--conicity", "0.2", "--pad-lateral-stiffness-mn", "0"], "--pad-lateral-stiffness-mn must be > 0"),
    (["--conicity", "0.2", "--yaw-damper-damping-kn", "-3"], "--yaw-damper-damping-kn must be > 0 kN s/m"),
    (["--conicity", "0.2", "--vehicle", "wheelset", "--yaw-damper-stiffness-mn", "6"],
     "the wheelset has no bogie frame for yaw dampers"),
])
def test_stability_bad_input__one_line_error(args, expected, capsys):
    assert main(["stability", *args]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1 and err.startswith("railsweep stability: error:")


def test_stability_car__prints_the_15_dof_cars_rigid_critical_speed(capsys):
    assert main(["stability", "--vehicle", "benchmark_car", "--conicity", "0.3"]) == 0
    printed, _ = _printed(capsys)
    car = lv.benchmark_car(0.3)
    speed, frequency = st.rigid_critical_speed(car, lv.benchmark_axle_load(), 10 / 3.6, 1000 / 3.6)
    assert printed["rigid"] == (pytest.approx(speed * 3.6, abs=0.051), pytest.approx(frequency, abs=0.0051))


def test_stability_car_with_yaw_dampers__is_the_stability_studys_cell(capsys):
    # the lateral_stability study's vehicle and field names: benchmark_car, a pair of yaw
    # dampers per bogie of the given damping and end stiffness, built here from the frames' and
    # body's yaw DOFs as the study test builds them
    assert main(["stability", "--vehicle", "benchmark_car", "--conicity", "0.1",
                 "--yaw-damper-damping-kn", "250", "--yaw-damper-stiffness-mn", "20"]) == 0
    printed, out = _printed(capsys)
    car = lv.with_yaw_dampers(lv.benchmark_car(0.1), [4, 6], body_yaw_dof=2, damping=250e3, stiffness=20e6)
    speed, frequency = st.rigid_critical_speed(car, lv.benchmark_axle_load(), 10 / 3.6, 1000 / 3.6)
    assert printed["rigid"] == (pytest.approx(speed * 3.6, abs=0.051), pytest.approx(frequency, abs=0.0051))
    assert "yaw dampers 250 kN s/m, end stiffness 20 MN/m" in out
    plain, _ = st.rigid_critical_speed(lv.benchmark_car(0.1), lv.benchmark_axle_load(), 10 / 3.6, 1000 / 3.6)
    assert printed["rigid"][0] > plain * 3.6   # the dampers delay hunting
