"""SSP 1.0 systems: export of the standard chains, the SSP reader, and the same file in libcosim and fmpy.

Reference: the SSP 1.0 XML schemas of the Modelica Association (``fmu/ssp_schema``, tag v1.0.1 of
github.com/modelica/ssp-standard), checked here with ``xmlschema`` -- a validator independent of the lxml
one the exporter uses on itself.  libcosim runs each file with its own SSP loader
(``CosimExecution.from_ssp_file``); fmpy 0.3's ``fmpy.ssp`` reads it with its own parser.
"""

import math
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.fmu import ssp
from fogcompass.fmu.chains import CHAINS, standard_chain
from fogcompass.fmu.contract import CONTRACTS
from fogcompass.fmu.cosim import CHAIN_CONNECTIONS
from fogcompass.fmu.cosim import CosimError, SystemSpec, chain_spec, run_system, typed_value
from fogcompass.hw.emulator import Emulator
from fogcompass.hw.profiles import load_profile
from fogcompass.model.angles import wrap_deg
from streams import start_when_reader_opens

pytestmark = pytest.mark.fmu

SCHEMA_DIR = Path(ssp.__file__).resolve().parent / "ssp_schema"
COMPASS = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"),
           ("compass", "roll_deg")]


@pytest.fixture(scope="module")
def chains(nat, py, tmp_path_factory):
    """Every standard chain written as .ssp (the Python FogImu for the live chain)."""
    out = tmp_path_factory.mktemp("ssp")
    return {name: ssp.write_ssp(standard_chain(name, nat, imu_dir=py if c.imu_binary == "shim" else None),
                                out / f"{name}.ssp", name=name)
            for name, c in CHAINS.items()}


def _schema(kind):
    import xmlschema

    return xmlschema.XMLSchema(str(SCHEMA_DIR / {"ssd": "SystemStructureDescription.xsd",
                                                 "ssv": "SystemStructureParameterValues.xsd"}[kind]))


def test_every_exported_chain_validates_against_the_ssp_1_0_schemas(chains, tmp_path):
    ssd_schema, ssv_schema = _schema("ssd"), _schema("ssv")
    for name, path in chains.items():
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            assert names[0] == "SystemStructure.ssd"
            assert {"resources/Platform.fmu", "resources/FogImu.fmu", "resources/Gyrocompass.fmu"} <= set(names)
            d = tmp_path / name
            zf.extractall(d)
        errors = list(ssd_schema.iter_errors(str(d / "SystemStructure.ssd")))
        assert errors == [], (name, errors[:3])
        ssvs = sorted(d.glob("resources/*.ssv"))
        assert [p.name for p in ssvs] == ["compass.ssv", "imu.ssv", "platform.ssv"]
        for p in ssvs:
            assert list(ssv_schema.iter_errors(str(p))) == [], (name, p.name)


def test_the_schema_check_finds_a_broken_document(chains):
    with zipfile.ZipFile(chains["static"]) as zf:
        text = zf.read("SystemStructure.ssd").decode()
    assert ssp.schema_problems(text.encode(), "ssd") == []
    broken = text.replace('kind="output"', 'kind="outgoing"', 1)
    problems = ssp.schema_problems(broken.encode(), "ssd")
    assert problems and "outgoing" in problems[0]
    assert not _schema("ssd").is_valid(broken)  # the independent validator agrees


@pytest.mark.parametrize("name", list(CHAINS))
def test_the_reader_gives_back_the_chain(chains, nat, py, name, tmp_path):
    spec = standard_chain(name, nat, imu_dir=py if CHAINS[name].imu_binary == "shim" else None)
    back = ssp.read_ssp(chains[name], tmp_path)
    assert list(back.fmus) == ["platform", "imu", "compass"]
    assert {a: Path(p).name for a, p in back.fmus.items()} == {a: Path(p).name for a, p in spec.fmus.items()}
    assert back.connections == spec.connections and back.scaling == {}
    assert (back.start, back.step, back.stop, back.name) == (0.0, spec.step, spec.stop, name)
    want = {}
    for a, v, value in spec.parameters:
        want[(a, v)] = value
    got = {(a, v): value for a, v, value in back.parameters}
    assert set(got) == set(want)
    for key, value in want.items():
        assert type(got[key]) in (float, int, bool, str)
        assert got[key] == (float(value) if isinstance(got[key], float) else value), key


def test_the_archive_is_reproducible(nat, tmp_path):
    spec = standard_chain("rotating", nat)
    a = ssp.write_ssp(spec, tmp_path / "a.ssp").read_bytes()
    b = ssp.write_ssp(spec, tmp_path / "b.ssp").read_bytes()
    assert a == b


def test_our_master_runs_the_ssp_as_the_spec(chains, nat):
    spec = standard_chain("rotating", nat)
    spec.stop = 40.0
    spec.records = COMPASS + [("imu", "gyro_x_deg_h"), ("platform", "table_angle_deg")]
    direct = run_system(spec)
    with ssp.open_system(chains["rotating"]) as s:
        s.stop, s.records = 40.0, spec.records
        via = run_system(s)
    for k in direct.values:
        np.testing.assert_array_equal(via[k], direct[k], err_msg=k)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["static", "turntable", "rotating", "moored_ship"])
def test_libcosim_runs_the_same_file(chains, name):
    """libcosim's own SSP loader on the exported file gives what libcosim driven by our spec gives, bit for bit.

    Against our Gauss-Seidel master: libcosim is Jacobi, one step of delay per connection.  Static platform:
    its IMU outputs at t are ours at t and its compass outputs at t ours at t - h, bit for bit.  Turning
    table: the IMU also sees the platform one step late, and the heading stays within 0.3 sigma of ours
    after 20 s.  Swaying base (method auto: the swaying method once the motion test sees the sway): an estimate
    after its 32 epochs in both, libcosim's within sigma of ours (its IMU sees the sway one step late)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (fogcompass[cosim]) is not installed")
    from fogcompass.fmu.libcosim_runner import run_ssp_libcosim, run_system_libcosim

    stop = 60.0
    records = COMPASS + [("imu", "gyro_x_deg_h"), ("platform", "roll_deg"), ("platform", "table_angle_deg")]
    lc = run_ssp_libcosim(chains[name], records, stop=stop)
    with ssp.open_system(chains[name]) as spec:
        spec.stop, spec.records = stop, records
        ours = run_system(spec)
        lc_spec = run_system_libcosim(spec, isolate=True)
    np.testing.assert_array_equal(lc.time, np.arange(0.0, stop + 1.0))
    for k in lc.values:  # libcosim's SSP loader = libcosim driven by our spec (same algorithm, same FMUs)
        np.testing.assert_array_equal(lc[k][1:], lc_spec[k][1:], err_msg=k)
    for k in ("platform.roll_deg", "platform.table_angle_deg"):  # no inputs: no delay
        np.testing.assert_array_equal(lc[k][1:], ours[k][1:], err_msg=k)
    heading, sigma = lc["compass.heading_deg"][2:], ours["compass.heading_sigma_deg"][1:-1]
    err = np.abs(wrap_deg(heading - ours["compass.heading_deg"][1:-1]))
    if name == "static":
        np.testing.assert_array_equal(lc["imu.gyro_x_deg_h"][1:], ours["imu.gyro_x_deg_h"][1:])
        for a, v in COMPASS:
            np.testing.assert_array_equal(lc[f"{a}.{v}"][2:], ours[f"{a}.{v}"][1:-1], err_msg=v)
    elif name in ("turntable", "rotating"):
        assert np.all(err[20:] <= 0.3 * sigma[20:]), np.max(err[20:] / sigma[20:])  # well inside the noise
        assert not np.array_equal(heading, ours["compass.heading_deg"][1:-1])
    else:
        assert np.all(np.isfinite(heading)) and np.all(sigma[:30] == 180.0)  # no estimate before 32 epochs
        assert np.all(sigma[40:] < 180.0) and np.all(err[40:] <= sigma[40:]), np.max(err[40:] / sigma[40:])


def test_fmpy_reads_and_runs_the_file(chains):
    """fmpy 0.3's SSP reader and master on the exported static chain.

    fmpy's ``simulate_ssp`` applies only a parameter set passed to it (not the SSD's bindings) and sets no
    String variables, so it gets the file's .ssv values under their component names, strings left out (each
    string parameter of the static chain equals its FMU's start value, so the system is the same).  Its
    master steps Jacobi with every connector starting at 0 (it propagates nothing at initialisation), and a
    row labelled t holds the values after the step t -> t + h.  So the IMU sees heading 0 in its first two
    steps, and from the third on its samples equal ours bit for bit.
    """
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd, read_ssv

    path = chains["static"]
    ssd = read_ssd(str(path))
    assert [c.name for c in ssd.system.elements] == ["platform", "imu", "compass"]
    assert len(ssd.system.connections) == len(CHAIN_CONNECTIONS) == 24
    params = []
    with zipfile.ZipFile(path) as zf, ssp.open_system(path) as spec:
        mds = {a: {v.name: v for v in ssp._md(Path(p), a).modelVariables} for a, p in spec.fmus.items()}
        for alias in spec.fmus:
            tmp = Path(spec.fmus[alias]).parent / f"{alias}.ssv"
            tmp.write_bytes(zf.read(f"resources/{alias}.ssv"))
            for p in read_ssv(str(tmp)).parameters:
                if p.type == "String":
                    assert p.value == mds[alias][p.name].start, (alias, p.name)
                else:
                    params.append(Parameter(name=f"{alias}.{p.name}", type=p.type, value=p.value))
        spec.stop, spec.records = 30.0, [("imu", "gyro_x_deg_h"), ("imu", "gyro_y_deg_h")]
        ours = run_system(spec)
    res = simulate_ssp(str(path), stop_time=30.0, step_size=1.0, parameter_set=ParameterSet(parameters=params))
    assert len(res) == 30 and res["time"][1] == 1.0
    for k in ("imu.gyro_x_deg_h", "imu.gyro_y_deg_h"):
        np.testing.assert_array_equal(res[k][2:], ours[k][3:], err_msg=k)
        assert res[k][0] != ours[k][1]  # the first step: heading 0 in fmpy


def _cli(args, capsys):
    rc = main(args)
    return rc, capsys.readouterr()


def test_cli_export_and_cosim(scenario_out, tmp_path, capsys):
    out = scenario_out("ssp-cli")
    target = tmp_path / "rot.ssp"
    rc, cap = _cli(["export-ssp", "rotating", "-o", str(target), "--fmu-dir", str(out / "fmu"),
                    "--set", "platform.heading0_deg=120", "--set", "imu.seed=7", "--step", "0.5", "--stop", "20"],
                   capsys)
    assert rc == 0 and "wrote" in cap.out and "step 0.5 s, stop 20 s" in cap.out
    spec = ssp.read_ssp(target, tmp_path / "x")
    p = {(a, v): val for a, v, val in spec.parameters}
    assert p[("platform", "heading0_deg")] == 120.0 and p[("imu", "seed")] == 7
    assert (spec.step, spec.stop) == (0.5, 20.0)
    csv = tmp_path / "out.csv"
    rc, cap = _cli(["cosim", str(target), "-o", str(csv), "--record", "compass.heading_deg", "platform.table_angle_deg"],
                   capsys)
    assert rc == 0
    lines = csv.read_text().splitlines()
    assert lines[0] == "time,compass.heading_deg,platform.table_angle_deg" and len(lines) == 42
    last = [float(x) for x in lines[-1].split(",")]
    assert last[0] == 20.0 and last[2] == pytest.approx(120.0)  # 6 deg/s for 20 s
    # every output when none is named; the unpacked folder runs as the archive
    d = tmp_path / "unpacked"
    with zipfile.ZipFile(target) as zf:
        zf.extractall(d)
    rc, cap = _cli(["cosim", str(d), "-o", str(tmp_path / "all.csv"), "--stop", "3"], capsys)
    header = (tmp_path / "all.csv").read_text().splitlines()[0].split(",")
    assert rc == 0 and header[0] == "time" and "imu.gyro_z_deg_h" in header and "compass.aligned" in header
    assert "platform.heading0_deg" not in header  # outputs only


def test_cli_export_converts_a_text_system_file(nat, tmp_path, capsys):
    spec = chain_spec(nat, stop=5.0)
    text = tmp_path / "sys.txt"
    text.write_text(spec.to_text())
    rc, cap = _cli(["export-ssp", str(text), "-o", str(tmp_path / "sys.ssp")], capsys)
    assert rc == 0
    back = ssp.read_ssp(tmp_path / "sys.ssp", tmp_path / "x")
    assert back.connections == spec.connections and back.stop == 5.0 and back.name == "sys"
    spec.records = back.records = [("compass", "heading_deg")]
    np.testing.assert_array_equal(run_system(back)["compass.heading_deg"], run_system(spec)["compass.heading_deg"])


def _unpacked(chains, name, tmp_path):
    d = tmp_path / name
    with zipfile.ZipFile(chains[name]) as zf:
        zf.extractall(d)
    return d


def _description(model, name):
    """The contract's description of variable ``name`` of FMU ``model``, as the SSD writes it (XML-escaped)."""
    from xml.sax.saxutils import escape

    return escape(next(v.description for v in CONTRACTS[model] if v.name == name), {'"': "&quot;"})


def _edit(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def test_a_linear_transformation_in_another_unit(chains, nat, tmp_path):
    """The IMU's heading input in rad with an offset of 10 deg there: it sees heading + 10 deg, so its samples
    are those of a platform at heading 40 (unit conversion deg -> rad, the transformation, rad -> deg)."""
    d = _unpacked(chains, "static", tmp_path)
    ssd = d / "SystemStructure.ssd"
    tag = f'<ssd:Connector name="heading_deg" kind="input" description="{_description("FogImu", "heading_deg")}">'
    _edit(ssd, tag + '\n            <ssc:Real unit="deg" />', tag + '\n            <ssc:Real unit="rad" />')
    _edit(ssd, 'startElement="platform" startConnector="heading_deg" endElement="imu" endConnector="heading_deg" />',
          f'startElement="platform" startConnector="heading_deg" endElement="imu" endConnector="heading_deg">'
          f'<ssc:LinearTransformation offset="{math.radians(10.0)!r}" /></ssd:Connection>')
    _edit(ssd, '</ssd:Units>', '<ssc:Unit name="rad"><ssc:BaseUnit rad="1" /></ssc:Unit></ssd:Units>')
    spec = ssp.read_ssp(d, tmp_path)
    assert spec.scaling[("imu", "heading_deg")] == pytest.approx((1.0, 10.0), rel=1e-12)
    spec.stop, spec.records = 10.0, [("imu", "gyro_x_deg_h"), ("imu", "gyro_y_deg_h")]
    got = run_system(spec)
    ref = chain_spec(nat, heading_deg=40.0, stop=10.0, records=spec.records)
    want = run_system(ref)
    for k in want.values:
        np.testing.assert_allclose(got[k][1:], want[k][1:], rtol=0, atol=1e-9)
    # written back, the scaling is a LinearTransformation in the FMUs' units
    again = ssp.read_ssp(ssp.write_ssp(spec, tmp_path / "scaled.ssp"), tmp_path / "again")
    assert again.scaling[("imu", "heading_deg")] == pytest.approx((1.0, 10.0), rel=1e-12)
    # the other builds refuse what they cannot do
    from fogcompass.fmu.native.host import HostError, host_script

    with pytest.raises(HostError, match="scales imu.heading_deg"):
        host_script(spec, tmp_path / "h")


def test_a_parameter_in_another_unit_is_converted(chains, tmp_path):
    d = _unpacked(chains, "static", tmp_path)
    ssv = d / "resources" / "platform.ssv"
    _edit(ssv, '<ssv:Real value="30.0" unit="deg" />', f'<ssv:Real value="{math.radians(30.0)!r}" unit="rad" />')
    _edit(ssv, '</ssv:Units>', '<ssc:Unit name="rad"><ssc:BaseUnit rad="1" /></ssc:Unit></ssv:Units>')
    spec = ssp.read_ssp(d, tmp_path)
    assert dict(((a, v), x) for a, v, x in spec.parameters)[("platform", "heading0_deg")] == pytest.approx(30.0)


@pytest.mark.parametrize("what, edit, message", [
    ("unknown parameter", ("platform.ssv", 'name="heading0_deg"', 'name="headng0_deg"'),
     r"parameter platform\.headng0_deg: the FMU Platform\.fmu has no such variable"),
    ("parameter type", ("imu.ssv", '<ssv:Integer value="0" />', '<ssv:Real value="0.5" />'),
     r"parameter imu\.seed is given as Real but the variable is Integer"),
    ("an output as parameter", ("compass.ssv", 'name="latitude_deg"', 'name="heading_deg"'),
     r"compass\.heading_deg: the variable has causality output and initial calculated \(a parameter set sets "
     r"parameters, inputs and variables with initial exact or approx\)$"),
    ("connector unit", ("SystemStructure.ssd", '<ssc:Real unit="deg/h" />', '<ssc:Real unit="m/s2" />'),
     r"units 'm/s2' and 'deg/h' have different dimensions"),
    ("unknown connector", ("SystemStructure.ssd", 'endConnector="heading_deg"', 'endConnector="headin_deg"'),
     r"component 'imu' declares no connector 'headin_deg'"),
    ("missing FMU", ("SystemStructure.ssd", 'source="resources/FogImu.fmu"', 'source="resources/Fog.fmu"'),
     r"component 'imu': its FMU .*Fog\.fmu does not exist"),
    ("schema", ("SystemStructure.ssd", 'kind="output"', 'kind="outgoing"'),
     r"not a valid SSP 1\.0 system structure description: line \d+"),
    ("remote FMU", ("SystemStructure.ssd", 'source="resources/FogImu.fmu"', 'source="http://x/FogImu.fmu"'),
     r"source 'http://x/FogImu\.fmu' is not a file in the system"),
    ("absolute source", ("SystemStructure.ssd", 'source="resources/FogImu.fmu"', 'source="/tmp/FogImu.fmu"'),
     r"source '/tmp/FogImu\.fmu' is not a file in the system \(only URIs relative to the SSD, inside its folder"),
    ("file URI", ("SystemStructure.ssd", 'source="resources/FogImu.fmu"', 'source="file:///tmp/FogImu.fmu"'),
     r"source 'file:///tmp/FogImu\.fmu' is not a file in the system"),
    ("out of the folder", ("SystemStructure.ssd", 'source="resources/FogImu.fmu"', 'source="../x/../../FogImu.fmu"'),
     r"source '\.\./x/\.\./\.\./FogImu\.fmu' points outside the system's folder"),
    ("parameter set out of the folder", ("SystemStructure.ssd", 'source="resources/imu.ssv"',
                                         'source="resources/../../imu.ssv"'),
     r"component 'imu', ParameterBinding 1: source 'resources/\.\./\.\./imu\.ssv' points outside"),
    ("non-finite parameter", ("imu.ssv", '<ssv:Real value="21.0278" unit="deg" />',
                              '<ssv:Real value="NaN" unit="deg" />'),
     r"\(resources/imu\.ssv\): parameter 'latitude_deg': value 'NaN' is not finite"),
    ("step not a number", ("SystemStructure.ssd", 'baseStepSize="1.0"', 'baseStepSize="one"'),
     r"DefaultExperiment osp:FixedStepAlgorithm baseStepSize = 'one' is not a number"),
    ("step not finite", ("SystemStructure.ssd", 'baseStepSize="1.0"', 'baseStepSize="INF"'),
     r"baseStepSize = 'INF' is not finite"),
    ("step not positive", ("SystemStructure.ssd", 'baseStepSize="1.0"', 'baseStepSize="-1"'),
     r"baseStepSize = '-1' is not > 0"),
    ("transformation not finite", ("SystemStructure.ssd",
                                   'endElement="imu" endConnector="heading_deg" />',
                                   'endElement="imu" endConnector="heading_deg"><ssc:LinearTransformation factor="NaN" />'
                                   '</ssd:Connection>'),
     r"connection \d+ \(platform\.heading_deg -> imu\.heading_deg\): LinearTransformation factor = 'NaN' is not finite"),
    ("two outputs", ("SystemStructure.ssd", 'endElement="imu" endConnector="heading_deg"',
                     'endElement="compass" endConnector="heading_deg"'),
     r"joins an output and an output; a connection runs from an output to an input"),
    ("connector twice", ("SystemStructure.ssd", '<ssd:Connector name="pitch_deg" kind="output" description="pitch of',
                         '<ssd:Connector name="roll_deg" kind="output" description="pitch of'),
     r"connector platform\.roll_deg: declared twice"),
    ("entity", ("SystemStructure.ssd", "<?xml version='1.0' encoding='UTF-8'?>",
                "<?xml version='1.0'?><!DOCTYPE x [<!ENTITY a 'b'>]>"),
     r"has a document type declaration"),
])
def test_bad_systems_are_refused_naming_the_problem(chains, tmp_path, what, edit, message):
    d = _unpacked(chains, "static", tmp_path)
    name, old, new = edit
    _edit(d / "resources" / name if name.endswith(".ssv") else d / name, old, new)
    with pytest.raises(ssp.SspError, match=message):
        ssp.read_ssp(d, tmp_path / "w")


def test_unsafe_and_broken_archives(chains, tmp_path):
    bad = tmp_path / "slip.ssp"
    with zipfile.ZipFile(chains["static"]) as src, zipfile.ZipFile(bad, "w") as zf:
        for i in src.infolist():
            zf.writestr(i, src.read(i))
        zf.writestr("../evil.txt", "x")
    with pytest.raises(ssp.SspError, match=r"entry '\.\./evil\.txt' points outside"):
        ssp.read_ssp(bad, tmp_path / "w")
    assert not (tmp_path / "evil.txt").exists()
    junk = tmp_path / "junk.ssp"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ssp.SspError, match="not an SSP archive"):
        ssp.read_ssp(junk, tmp_path / "w2")
    empty = tmp_path / "empty.ssp"
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("readme.txt", "x")
    with pytest.raises(ssp.SspError, match="no SystemStructure.ssd"):
        ssp.read_ssp(empty, tmp_path / "w3")


def test_no_step_and_bad_values(chains, nat, tmp_path, capsys):
    d = _unpacked(chains, "static", tmp_path)
    ssd = d / "SystemStructure.ssd"
    text = ssd.read_text()
    a, b = text.index("<ssd:Annotations>", text.index("<ssd:DefaultExperiment")), text.index("</ssd:Annotations>")
    ssd.write_text(text[:a] + text[b + len("</ssd:Annotations>"):])
    rc = main(["cosim", str(d), "--stop", "2"])
    assert rc == 2 and "pass --step S" in capsys.readouterr().err
    assert main(["cosim", str(d), "--stop", "2", "--step", "1"]) == 0
    spec = standard_chain("static", nat)
    spec.parameters.append(("imu", "seed", "many"))
    with pytest.raises(CosimError, match=r"imu\.seed: value 'many' is not a valid Integer"):
        ssp.write_ssp(spec, tmp_path / "x.ssp")
    assert not (tmp_path / "x.ssp").exists()


def test_a_failed_export_keeps_the_old_file(nat, tmp_path, capsys):
    target = tmp_path / "keep.ssp"
    target.write_bytes(b"old")
    rc = main(["export-ssp", "static", "-o", str(target), "--fmu-dir", str(tmp_path / "fmu"),
               "--set", "compass.methd=raw"])
    err = capsys.readouterr().err
    assert rc == 2 and "compass.methd" in err and target.read_bytes() == b"old"
    assert main(["export-ssp", "nochain", "-o", str(target)]) == 2
    assert "neither a chain" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.pty
def test_the_live_chain_runs_from_its_ssp_on_a_serial_port(nat, py, tmp_path):
    """The exported live chain with its port set to an emulated noise-free KVH 1750 on a pseudo-terminal: the
    compass finds the unit's heading (float32 frames)."""
    em = Emulator(load_profile("kvh1750-a"), heading_deg=123.4, pitch_deg=2.0, roll_deg=-1.0, noise_profile="ideal")
    port = em.open()
    spec = standard_chain("live", nat, imu_dir=py)
    spec.parameters += [("imu", "source", f"serial:{port}?frame_profile=kvh1750-a&timeout=30"),
                        ("compass", "noise_profile", "none")]
    spec.stop = 4.0
    path = ssp.write_ssp(spec, tmp_path / "live.ssp")
    try:
        with ssp.open_system(path) as s, start_when_reader_opens(em, port):
            s.records = [("compass", "heading_deg"), ("imu", "samples_in_step")]
            res = run_system(s)
    finally:
        em.close()
    assert np.all(res["imu.samples_in_step"][1:] == 1000)
    assert abs(wrap_deg(res["compass.heading_deg"][-1] - 123.4)) < 2e-4


def test_the_live_chain_names_an_unplugged_port(nat, py, tmp_path):
    spec = standard_chain("live", nat, imu_dir=py)
    spec.parameters.append(("imu", "source", "serial:/dev/fogcompass-no-such-port?frame_profile=kvh1750-a"))
    spec.stop = 2.0
    path = ssp.write_ssp(spec, tmp_path / "live.ssp")
    with ssp.open_system(path) as s:
        s.records = [("compass", "heading_deg"), ("imu", "sensor_ok"), ("imu", "samples_in_step")]
        res = run_system(s)
    assert np.all(res["imu.sensor_ok"][1:] == 0) and np.all(res["imu.samples_in_step"] == 0)
    assert any("fogcompass-no-such-port" in m for _, _, m in res.logs["imu"]), res.logs["imu"][:3]


def test_cleanup_of_the_unpacked_archive(chains):
    with ssp.open_system(chains["static"]) as spec:
        folder = Path(spec.fmus["imu"]).parent.parent
        assert (folder / "SystemStructure.ssd").is_file()
    assert not folder.exists()


@pytest.mark.parametrize("text, value", [("1", True), ("True", True), (" yes ", True), ("ON", True),
                                         ("0", False), ("false", False), ("No", False), ("off", False)])
def test_boolean_text_values(text, value):
    assert typed_value(SimpleNamespace(name="override_theta", type="Boolean"), text) is value


@pytest.mark.parametrize("text", ["2", "", "maybe", "truee"])
def test_a_boolean_that_is_no_boolean_is_refused(text):
    with pytest.raises(CosimError, match=rf"override_theta: value {text!r} is not a valid Boolean"):
        typed_value(SimpleNamespace(name="override_theta", type="Boolean"), text)


def test_a_document_type_declaration_in_another_encoding_is_refused(chains, tmp_path):
    d = _unpacked(chains, "static", tmp_path)
    ssd = d / "SystemStructure.ssd"
    text = ssd.read_text().replace("<?xml version='1.0' encoding='UTF-8'?>",
                                   '<?xml version="1.0" encoding="UTF-16"?><!DOCTYPE x [<!ENTITY e "expanded">]>')
    ssd.write_bytes(text.encode("utf-16"))
    with pytest.raises(ssp.SspError, match="has a document type declaration"):
        ssp.read_ssp(d, tmp_path / "w")


def test_prefix_and_the_precedence_of_the_system_s_bindings(chains, tmp_path):
    """SSP 1.0 sec. 5.3.4: a binding's prefix is prepended to the names of its source, and a system binding
    wins over a component one.  The platform's own set (bare names) bound at the system with prefix
    'platform.', at heading 45: the component's binding says 30, the system's 45 wins."""
    d = _unpacked(chains, "static", tmp_path)
    ssv = (d / "resources" / "platform.ssv").read_text()
    assert '<ssv:Real value="30.0" unit="deg" />' in ssv
    (d / "resources" / "system.ssv").write_text(ssv.replace('"30.0"', '"45.0"'))
    _edit(d / "SystemStructure.ssd", '<ssd:System name="static">',
          '<ssd:System name="static"><ssd:ParameterBindings>'
          '<ssd:ParameterBinding source="resources/system.ssv" prefix="platform." /></ssd:ParameterBindings>')
    spec = ssp.read_ssp(d, tmp_path / "w")
    assert dict(((a, v), x) for a, v, x in spec.parameters)[("platform", "heading0_deg")] == 45.0
    spec.stop, spec.records = 2.0, [("platform", "heading_deg")]
    assert run_system(spec)["platform.heading_deg"] == pytest.approx([45.0] * 3, abs=1e-12)


def test_start_and_end_do_not_give_the_direction(chains, tmp_path):
    d = _unpacked(chains, "static", tmp_path)
    want = ssp.read_ssp(d, tmp_path / "w").connections
    _edit(d / "SystemStructure.ssd",
          'startElement="platform" startConnector="heading_deg" endElement="imu" endConnector="heading_deg"',
          'startElement="imu" startConnector="heading_deg" endElement="platform" endConnector="heading_deg"')
    assert ssp.read_ssp(d, tmp_path / "w2").connections == want


def test_a_system_without_stop_time_needs_stop(chains, tmp_path, capsys):
    d = _unpacked(chains, "static", tmp_path)
    _edit(d / "SystemStructure.ssd", 'stopTime="600.0"', "")
    assert main(["cosim", str(d), "-o", str(tmp_path / "o.csv")]) == 2
    assert "gives no stop time (DefaultExperiment stopTime): pass --stop S" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()
    assert main(["cosim", str(d), "--stop", "2", "-o", str(tmp_path / "o.csv")]) == 0
    assert len((tmp_path / "o.csv").read_text().splitlines()) == 4  # the header, t = 0, 1, 2


def test_cosim_does_not_write_over_the_system_s_files(chains, tmp_path, capsys):
    d = _unpacked(chains, "static", tmp_path)
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    for target in (d / "SystemStructure.ssd", d / "resources" / "imu.ssv", d / "resources" / "FogImu.fmu"):
        assert main(["cosim", str(d), "--stop", "2", "-o", str(target)]) == 2
        assert "is a file of the system" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before


def test_an_output_with_initial_exact_in_a_parameter_set(chains, tmp_path):
    """SSP lets a parameter set give an output with initial exact (Platform.heading_deg): the reader applies
    it as the standard says; the writer refuses it (libcosim refuses it) and names the parameter to use."""
    d = _unpacked(chains, "static", tmp_path)
    _edit(d / "resources" / "platform.ssv", 'name="heading0_deg"', 'name="heading_deg"')
    spec = ssp.read_ssp(d, tmp_path / "w")
    assert ("platform", "heading_deg", 30.0) in spec.parameters
    spec.stop, spec.records = 2.0, [("platform", "heading_deg")]
    assert run_system(spec)["platform.heading_deg"] == pytest.approx([30.0] * 3, abs=1e-12)
    with pytest.raises(ssp.SspError, match=r"platform\.heading_deg: the variable is an output; libcosim's SSP loader "
                                           r"refuses .*; its start value follows the parameter platform\.heading0_deg, set that instead"):
        ssp.write_ssp(spec, tmp_path / "x.ssp")
    assert not (tmp_path / "x.ssp").exists()


@pytest.mark.parametrize("scale", ["", " scale 3600 0"])
def test_a_text_system_between_two_units_exports_to_the_same_numbers(nat, tmp_path, scale):
    """The text master passes a value as it is (times its scale); the exported file says so with
    suppressUnitConversion, so our SSP reader (which converts units otherwise) and libcosim (which reads no
    units) run what the text file runs."""
    text = tmp_path / "sys.txt"
    text.write_text(f"fmu platform {nat}/Platform.fmu\nfmu compass {nat}/Gyrocompass.fmu\nset platform.mode = sway\n"
                    f"connect platform.rate_z_deg_s -> compass.gyro_z_deg_h{scale}\n"
                    "connect platform.heading_deg -> compass.gyro_x_deg_h\n"
                    "record platform.rate_z_deg_s compass.gyro_z_deg_h compass.gyro_x_deg_h\nstep 1\nstop 5\n")
    spec = SystemSpec.load(text)
    archive = ssp.write_ssp(spec, tmp_path / "sys.ssp")
    with zipfile.ZipFile(archive) as zf:
        assert zf.read("SystemStructure.ssd").count(b'suppressUnitConversion="true"') == 2
    back = ssp.read_ssp(archive, tmp_path / "w")
    back.records = spec.records
    want, got = run_system(spec), run_system(back)
    assert np.abs(want["platform.rate_z_deg_s"]).max() > 0.01  # the platform sways: a real signal
    for k in want.values:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


def test_a_connector_unit_stands_for_an_fmu_variable_without_one(chains, tmp_path):
    """SSP: a connector's unit applies to its variable; where the FMU gives the variable no unit, the value is
    in the connector's.  The platform's heading output stripped of its unit in the FMU and declared in rad on
    its connector: the IMU (deg) gets it times 180/pi."""
    d = _unpacked(chains, "static", tmp_path)
    fmu = d / "resources" / "Platform.fmu"
    with zipfile.ZipFile(fmu) as src:
        entries = [(i, src.read(i)) for i in src.infolist()]
    md = next(data for i, data in entries if i.filename == "modelDescription.xml").decode()
    at = md.index('name="heading_deg"')
    end = md.index("/>", md.index("<Real", at))
    assert 'unit="deg"' in md[at:end] and 'declaredType="type_deg"' in md[at:end]
    md = md[:at] + md[at:end].replace(' unit="deg"', "").replace(' declaredType="type_deg"', "") + md[end:]
    with zipfile.ZipFile(fmu, "w") as zf:
        for i, data in entries:
            zf.writestr(i, md.encode() if i.filename == "modelDescription.xml" else data)
    ssd = d / "SystemStructure.ssd"
    tag = f'<ssd:Connector name="heading_deg" kind="output" description="{_description("Platform", "heading_deg")}">'
    _edit(ssd, tag + '\n            <ssc:Real unit="deg" />', tag + '\n            <ssc:Real unit="rad" />')
    _edit(ssd, '</ssd:Units>', '<ssc:Unit name="rad"><ssc:BaseUnit rad="1" /></ssc:Unit></ssd:Units>')
    spec = ssp.read_ssp(d, tmp_path / "w")
    assert spec.scaling[("imu", "heading_deg")] == pytest.approx((180.0 / math.pi, 0.0), rel=1e-15)
