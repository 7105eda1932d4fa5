"""One FMU instance through fmpy with its log messages collected, for the tests of both builds."""

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmi_logging import logging_callbacks


class Slave:
    """One FMU instance through fmpy (logs collected)."""

    def __init__(self, fmu_dir, name, tmp, instance="i", unzip=None):
        """``unzip``: an already extracted copy of the FMU to use (else it is extracted below ``tmp``)."""
        path = str(fmu_dir / f"{name}.fmu")
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        if unzip is None:
            unzip = extract(path, unzipdir=str(tmp / f"{name}_{instance}_{id(self)}"))
        self.unzip = str(unzip)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.messages = []
        self._cb = logging_callbacks(self.messages)
        self.fmu.instantiate(callbacks=self._cb)

    def start(self, **values):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        for k, v in values.items():
            if isinstance(v, bool):
                self.fmu.setBoolean([self.vr[k]], [v])
            elif isinstance(v, int):
                self.fmu.setInteger([self.vr[k]], [v])
            elif isinstance(v, str):
                self.fmu.setString([self.vr[k]], [v])
            else:
                self.fmu.setReal([self.vr[k]], [float(v)])

    def real(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def integer(self, *names):
        return self.fmu.getInteger([self.vr[n] for n in names])

    def free(self):
        self.fmu.freeInstance()
