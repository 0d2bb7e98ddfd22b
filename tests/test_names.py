"""railsweep.kernels.names is the one table of the names a user types; the libraries and the
kernel's code tables hold exactly those names, and the table loads without the numerics."""

import subprocess
import sys

import pytest

from railsweep.kernels import contact, irregularity, names, presets, simulation, track


def test_names__import_without_numpy_scipy_numba():
    code = ("import sys, railsweep.kernels.names; "
            "print(sorted(m for m in ('numpy', 'scipy', 'numba', 'xarray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", names.TRACK_PRESETS)
def test_every_listed_track_preset__builds(name):
    assert presets.track(name).name == name


@pytest.mark.parametrize("name", names.VEHICLE_PRESETS)
def test_every_listed_vehicle_preset__builds(name):
    assert presets.vehicle(name).name == name


def test_track_library__holds_only_the_listed_presets():
    assert set(presets._TRACKS) == set(names.TRACK_PRESETS)


@pytest.mark.parametrize("name", names.PSD_NAMES)
def test_every_listed_psd__is_in_the_library(name):
    assert irregularity.psd(name).name == name


def test_psd_library__holds_only_the_listed_spectra():
    assert set(irregularity._LIBRARY) == set(names.PSD_NAMES)


def test_contact_law_table__one_row_per_law_with_a_solver_words_and_units():
    """Every law has its own code, a solver the kernels know, words for the report and, when
    it has its own parameter, a unit and a sanity range the study checks it against."""
    table = names.CONTACT_LAW_TABLE
    assert len({law.code for law in table}) == len({law.name for law in table}) == len(table)
    assert {law.solver for law in table} <= {"linear", "newton", "complementarity", "prescribed"}
    assert all(law.words for law in table)
    assert names.CONTACT_LAWS == tuple(law.name for law in table if law.name != "force")
    for law in table:
        if law.parameter is not None:
            parameter = law.parameter
            assert names.LAW_PARAMETERS[parameter.name] is parameter
            assert parameter.unit and 0 < parameter.low < parameter.high and parameter.words


def test_kernel_tables__are_the_names_tables():
    assert contact.LAWS is names.LAW_CODES
    assert set(names.CONTACT_LAWS) | {"force"} == set(contact.LAWS)
    assert names.DEFAULT_CONTACT in names.CONTACT_LAWS
    assert contact.FLAT_KINDS is names.FLAT_KIND_CODES
    assert simulation.INTEGRATORS is names.INTEGRATORS
    assert names.DEFAULT_INTEGRATOR in names.INTEGRATORS
    assert (track.BEAMS, track.FOUNDATIONS, track.END_CONDITIONS) == (
        names.BEAMS, names.FOUNDATIONS, names.END_CONDITIONS)
    assert irregularity.BAND_D1 is names.BAND_D1


def test_kernel_law_constants__are_the_law_codes():
    """The Numba laws compare contact-law codes with module constants of contact.py (a global
    is frozen into the compiled code): they must be the codes the names table gives, and the
    integrator must use the same ones."""
    from railsweep.kernels import integrate
    assert {law: getattr(contact, law.upper()) for law in names.LAW_CODES} == names.LAW_CODES
    for law in ("linear", "rigid", "force", "adaptive"):
        assert getattr(integrate, law.upper()) == names.LAW_CODES[law]
    assert {kind: getattr(contact, kind.upper()) for kind in names.FLAT_KIND_CODES} == (
        names.FLAT_KIND_CODES)
