"""The standard Platform -> FogImu -> Gyrocompass chains, one per use, as systems.

Each chain is :func:`fogcompass.fmu.cosim.chain_spec` (aliases ``platform``, ``imu``,
``compass``; the paper's site, ``imu500``, 100 Hz, vehicle heading 30 deg) with the
settings of one start-up case.  ``fogcompass export-ssp CHAIN`` writes one as an SSP
file with its FMUs inside (:func:`fogcompass.fmu.ssp.write_ssp`).

=============  ==================================================================  =============
chain          what it is                                                          FogImu
=============  ==================================================================  =============
static         a static vehicle, method ``best``, 10 min                           native
turntable      the IMU on an indexing table: 4 positions (0, 90, 180, 270 deg),    native
               27 s dwell, 10 deg/s slews; method ``indexed``, 5 min
rotating       the IMU on a table turning continuously at 6 deg/s; method          native
               ``indexed``, 5 min (the demo's rotating start-up)
moored_ship    the Platform's default sway (roll 2 deg / 8 s, pitch 1 deg / 6 s,   native
               yaw 0.5 deg / 15 s), method ``auto``, 10 min: ``best`` while the
               motion test cannot tell, then the swaying method
               (:mod:`fogcompass.model.moving_base`); with ``--set
               compass.method=best`` it shows how the static methods fail
live           a live IMU on a serial port (``imu.source = serial:...``, default   Python
               ``/dev/ttyUSB0``, kvh1750-a frames at 1000 Hz: the compass's        (shim)
               ``sample_rate_hz`` = 1000), method ``best``, 10 min
=============  ==================================================================  =============

All chains step the FMUs at 1 s (100 IMU samples per step, 1000 on the live chain).  The live chain's FogImu
is the Python build (the serial and replay sources live there; it runs with the Python
installation that built it); its Platform still runs but the IMU's data come from the
port.  Set the port with ``--set imu.source=serial:PORT?frame_profile=P&baud=B``.
"""

from __future__ import annotations

from typing import NamedTuple

from fogcompass.fmu.cosim import CosimError, SystemSpec, chain_spec

__all__ = ["Chain", "CHAINS", "chain_names", "standard_chain"]


class Chain(NamedTuple):
    """One standard chain: its name, a line on what it is, its :func:`~fogcompass.fmu.cosim.chain_spec` settings, its FogImu build."""

    name: str
    description: str
    settings: dict
    imu_binary: str = "native"


CHAINS = {c.name: c for c in (
    Chain("static", "static vehicle, method best, 600 s",
          {"method": "best", "step": 1.0, "stop": 600.0}),
    Chain("turntable", "IMU on an indexing table: 4 positions, 27 s dwell, 10 deg/s slews; method indexed, 300 s",
          {"method": "indexed", "step": 1.0, "stop": 300.0,
           "platform": {"table_mode": "positions", "table_positions": 4, "table_dwell_s": 27.0,
                        "table_slew_rate_deg_s": 10.0}}),
    Chain("rotating", "IMU on a table turning at 6 deg/s; method indexed, 300 s",
          {"method": "indexed", "step": 1.0, "stop": 300.0,
           "platform": {"table_mode": "continuous", "table_rate_deg_s": 6.0}}),
    Chain("moored_ship", "swaying base (the Platform's default sway), method auto, 600 s",
          {"method": "auto", "step": 1.0, "stop": 600.0, "platform": {"mode": "sway"}}),
    Chain("live", "live IMU on a serial port (imu.source), method best, 600 s",
          {"method": "best", "step": 1.0, "stop": 600.0,
           "imu": {"source": "serial:/dev/ttyUSB0?frame_profile=kvh1750-a&baud=921600"},
           "compass": {"sample_rate_hz": 1000.0}},
          imu_binary="shim"),
)}


def chain_names() -> tuple:
    """The standard chains' names."""
    return tuple(CHAINS)


def standard_chain(name: str, fmu_dir, imu_dir=None) -> SystemSpec:
    """The standard chain ``name`` as a :class:`~fogcompass.fmu.cosim.SystemSpec` on the FMUs in ``fmu_dir``.

    ``imu_dir``: where the FogImu of a chain whose FogImu is the Python build (``live``) is
    (default ``fmu_dir``).
    """
    try:
        chain = CHAINS[name]
    except KeyError:
        raise CosimError(f"chain {name!r}: expected one of {', '.join(CHAINS)}") from None
    spec = chain_spec(fmu_dir, **chain.settings)
    if imu_dir is not None:
        spec.fmus["imu"] = type(spec.fmus["imu"])(imu_dir) / "FogImu.fmu"
    spec.name = name
    return spec
