"""The chain as one fmpy container FMU: valid, simulates with fmpy, equals our master one step later.

fmpy's container steps its components Jacobi-style (all ``doStep`` with the
inputs they hold, then copy the connections), so each connection delays by one
internal step h; the Gyrocompass skips the first step (FogImu's initial outputs,
``samples_in_step = 0``), so the container's outputs are ours one step later, exactly.
"""

import json
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fogcompass.fmu.container import build_chain_container
from fogcompass.fmu.cosim import CosimError, chain_spec, run_system
from fogcompass.model import site

IMU_OUT = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
CHAIN = dict(heading_deg=30.0, noise_profile="imu500", seed=3, method="best", step=1.0, stop=120.0)
RECORDS = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "aligned")] + [
    ("imu", n) for n in IMU_OUT]


@pytest.fixture(scope="module", params=["native", "pythonfmu"])
def built(request, fmu_builds, tmp_path_factory):
    d = tmp_path_factory.mktemp(f"container_{request.param}")
    fmus = fmu_builds(request.param)
    container = build_chain_container(fmus, d / "out" / "FogcompassChain.fmu", **CHAIN)
    return fmus, container


def _ours(fmus, **chain):
    """Our master's run of the same chain."""
    return run_system(chain_spec(fmus, records=RECORDS, **chain))


def test_container_validates_and_exposes_the_chain(built):
    _, container = built
    assert validate_fmu(str(container)) == []
    md = read_model_description(str(container))
    v = {x.name: x for x in md.modelVariables}
    for name in ("heading_deg", "heading_sigma_deg", "aligned"):
        assert v[name].causality == "output"
    assert v["heading_deg"].unit == "deg" and v["aligned"].type == "Boolean"
    assert {o.variable.name for o in md.outputs} == {"heading_deg", "heading_sigma_deg", "aligned"}
    assert all(o.dependencies == [] for o in md.outputs)
    main = {"platform_heading_deg": "30.0", "latitude_deg": str(site.LATITUDE_DEG), "seed": "3"}
    for name, start in main.items():
        assert v[name].causality == "parameter" and v[name].start == start
    assert v["imu_noise_profile"].start == "imu500" and v["compass_method"].start == "best"
    native = "native" in str(container)
    assert md.coSimulation.needsExecutionTool == (not native)  # nested pythonfmu FMUs need a Python
    with zipfile.ZipFile(container) as z:
        assert "Container.zip" not in z.namelist()  # fmpy's self-included archive is dropped
        conf = json.loads(z.read("resources/container.json"))
    # 6 platform -> imu, 7 imu -> compass (incl. samples_in_step), the encoder platform -> imu -> compass
    assert len(conf["connections"]) == 24
    assert {c["variableType"] for c in conf["connections"]} == {"Float64", "Int32"}  # fmpy writes "Real": repaired
    assert conf["parallelDoStep"] is False and conf["fixedStepSize"] == 1.0
    latitude = conf["variables"][list(v).index("latitude_deg") - 1]  # container VR 0 is time
    assert len(latitude["mappings"]) == 2  # FogImu and Gyrocompass


def test_container_heading_equals_master_one_step_later(built):
    """simulate_fmu, 120 s at 1 s: the container's heading and sigma at t are our master's at t - 1 s.

    fmpy's container is Jacobi-type (one step per connection); the Gyrocompass skips the first
    step, whose inputs are FogImu's initial outputs (samples_in_step = 0), so it sees exactly our
    samples one step later: equal to 1e-12 (measured: bit for bit).
    """
    fmus, container = built
    res = simulate_fmu(str(container), stop_time=120.0, output_interval=1.0)
    np.testing.assert_allclose(res["time"], np.arange(121.0), rtol=0, atol=1e-9)
    ours = _ours(fmus, **CHAIN)
    np.testing.assert_allclose(res["heading_deg"][2:], ours["compass.heading_deg"][1:-1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res["heading_sigma_deg"][2:], ours["compass.heading_sigma_deg"][1:-1],
                               rtol=1e-12, atol=1e-12)
    assert abs(res["heading_deg"][-1] - 30.0) < 4 * res["heading_sigma_deg"][-1]


def test_container_parameters_reach_every_component(built):
    """Container start values (heading, latitude on IMU and compass, seed) equal a chain built with them.

    The sigma depends on the compass's latitude (N / (U cos(lat) sqrt(T))), the samples on the
    IMU's latitude and seed, the heading on the platform: an exact match checks every mapping.
    """
    fmus, container = built
    res = simulate_fmu(str(container), stop_time=40.0, output_interval=1.0,
                       start_values={"platform_heading_deg": 200.0, "latitude_deg": 45.0, "seed": 5})
    ours = _ours(fmus, **dict(CHAIN, heading_deg=200.0, latitude_deg=45.0, seed=5, stop=40.0))
    np.testing.assert_allclose(res["heading_deg"][2:], ours["compass.heading_deg"][1:-1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res["heading_sigma_deg"][2:], ours["compass.heading_sigma_deg"][1:-1],
                               rtol=1e-12, atol=1e-12)
    assert abs(res["heading_deg"][-1] - 200.0) < 4 * res["heading_sigma_deg"][-1]


def test_build_errors_name_the_cause(built, tmp_path):
    fmus, _ = built
    with pytest.raises(CosimError, match="FMU 'compass' has no variable 'nosuch'"):
        build_chain_container(fmus, tmp_path / "x.fmu", compass={"nosuch": 1})
    with pytest.raises(CosimError, match="records: a container FMU exposes its outputs"):
        build_chain_container(fmus, tmp_path / "x.fmu", records=[("compass", "heading_deg")])
    with pytest.raises(CosimError, match=r"latitude_deg sets imu.latitude_deg and compass.latitude_deg together"):
        build_chain_container(fmus, tmp_path / "x.fmu", imu={"latitude_deg": 10.0})
    with pytest.raises(CosimError, match=r"platform_positions: value 'many' is not a valid Integer"):
        build_chain_container(fmus, tmp_path / "x.fmu", platform={"positions": "many"})
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CosimError, match="FMU 'platform': no such file"):
        build_chain_container(empty, tmp_path / "x.fmu")
