"""Shared fixtures: the FMUs are built once per test session and binary."""

import pytest

from fogcompass.fmu.build import build_fmus

#: the two builds of the one contract: the native C FMUs and the pythonfmu slaves behind the shim
BUILDS = ("native", "shim")


@pytest.fixture(scope="session")
def fmu_builds(tmp_path_factory):
    """``fmu_builds(binary)``: a folder with all four FMUs of that binary (built on first use)."""
    built = {}

    def get(binary: str):
        if binary not in built:
            d = tmp_path_factory.mktemp(f"fmus_{binary}")
            build_fmus(d, binary=binary, platforms="host")
            built[binary] = d
        return built[binary]

    return get

