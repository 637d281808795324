"""Shared fixtures: the real data in ../shared/data and the OpenCL devices."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run, so that CI is
# reproducible; HYPOTHESIS_PROFILE=explore draws new ones (that is how
# the open-cylinder case in the issue notes was found).
settings.register_profile("repro", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repro"))

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def data_file(name: str) -> Path:
    p = DATA / name
    if not p.exists():
        if os.environ.get("CI"):
            raise FileNotFoundError(f"CI must have ../shared/data beside the clone; missing {p}")
        pytest.skip(f"real data not available: {p}")
    return p


@pytest.fixture(scope="session")
def bunny_points() -> np.ndarray:
    from topoest_cl import io

    return io.read_points(data_file("stanford-bunny.obj"))


def pytest_generate_tests(metafunc):
    # every kernel test runs on every available OpenCL device
    if "cl_device" in metafunc.fixturenames:
        from topoest_cl.device import all_devices

        devs = all_devices()
        metafunc.parametrize("cl_device", devs, ids=[d.info.label for d in devs])
