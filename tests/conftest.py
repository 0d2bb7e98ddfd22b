"""Shared fixtures."""

import textwrap
from pathlib import Path

import pytest

# A study small enough to run many times in the tests: 2 speeds x 2 stiffness ratios x
# 8 realisations of a quarter bogie over a 5 m window (32 runs of ~0.05 s).
TINY_STUDY = textwrap.dedent("""\
    [study]
    name = "tiny"

    [model]
    evaluation_length = 5.0
    run_in = 3.0
    boundary = 3.0

    [model.track]
    preset = "ballasted_uic60"

    [model.vehicle]
    preset = "quarter_bogie"

    [axes]
    speed_kmh = [160, 320]

    [axes.stiffness_ratio]
    values = [0.5, 2.0]
    layers = ["ballast_stiffness", "subgrade_stiffness"]

    [monte_carlo]
    realisations = 8
    seed = 11
    psd = "german_low"
    band_m = [3.0, 25.0]

    [outputs]
    store = "{store}"
    histories = ["contact_force"]
    history_dt = 0.002

    [execution]
    batch_size = {batch_size}
    workers = 2
    """)


def study_writer(root: Path):
    """write(name, text=TINY_STUDY, batch_size=8) -> path of a study file under ``root`` whose
    store is root / f"{name}.zarr"; ``text`` may use {store} and {batch_size}."""

    def write(name: str, text: str = TINY_STUDY, batch_size: int = 8) -> Path:
        path = root / f"{name}.toml"
        path.write_text(text.format(store=(root / f"{name}.zarr").as_posix(),
                                    batch_size=batch_size))
        return path

    return write


@pytest.fixture
def write_study(tmp_path):
    """``study_writer`` in this test's tmp_path."""
    return study_writer(tmp_path)


@pytest.fixture(scope="module")
def module_write_study(tmp_path_factory):
    """``study_writer`` in one temporary directory shared by a test module."""
    return study_writer(tmp_path_factory.mktemp("studies"))


@pytest.fixture(scope="session")
def tiny_study_text():
    """The TOML text of the tiny study (placeholders {store} and {batch_size})."""
    return TINY_STUDY


# --- one LocalCluster for the session ---------------------------------------------------------
#
# Starting a LocalCluster (two worker processes importing railsweep and loading the Numba cache)
# costs seconds per run_study. Every in-process run_study without a scheduler address runs on
# one cluster for the whole session instead, started by the first run that needs it (a session
# that runs no study starts none). Tests about a cluster of their own (worker counts, start-up,
# interruption, killed processes, an external scheduler) are marked ``own_cluster`` and start
# theirs as `railsweep run` does; RAILSWEEP_TEST_OWN_CLUSTERS=1 gives every run its own.
# `railsweep run` in a subprocess always starts its own.


class SessionCluster:
    """``run.connect`` for the session: a scheduler address connects as usual; without one the
    session's LocalCluster (2 single-threaded workers, like `railsweep run`) is used and left
    running."""

    __name__ = "connect"   # run.in_background names its thread after the function

    def __init__(self, own_connect):
        self.own_connect = own_connect
        self.cluster = None

    def __call__(self, scheduler, workers, dashboard_address):
        from distributed import Client

        from railsweep.pipeline.execute import run as pipeline_run
        if scheduler:
            return self.own_connect(scheduler, workers, dashboard_address)
        if self.cluster is None:
            self.cluster = pipeline_run.local_cluster(2, ":0")
        return Client(self.cluster), None

    def close(self):
        if self.cluster is not None:
            self.cluster.close()


@pytest.fixture(scope="session", autouse=True)
def session_cluster():
    """The session's :class:`SessionCluster`, patched in as ``run.connect`` (None with
    RAILSWEEP_TEST_OWN_CLUSTERS=1)."""
    import os
    if os.environ.get("RAILSWEEP_TEST_OWN_CLUSTERS"):
        yield None
        return
    from railsweep.pipeline.execute import run as pipeline_run
    shared = SessionCluster(pipeline_run.connect)
    patch = pytest.MonkeyPatch()
    patch.setattr(pipeline_run, "connect", shared)
    yield shared
    patch.undo()
    shared.close()


@pytest.fixture(autouse=True)
def own_cluster(request, session_cluster):
    """Tests marked ``own_cluster`` connect (start their LocalCluster) as `railsweep run` does."""
    if session_cluster is None or request.node.get_closest_marker("own_cluster") is None:
        yield
        return
    from railsweep.pipeline.execute import run as pipeline_run
    patch = pytest.MonkeyPatch()
    patch.setattr(pipeline_run, "connect", session_cluster.own_connect)
    yield
    patch.undo()
