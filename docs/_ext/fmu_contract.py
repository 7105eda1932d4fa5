"""Sphinx extension: the FMU variable tables, generated from :mod:`fogcompass.fmu.contract`."""


def setup(app):
    return {"parallel_read_safe": True, "parallel_write_safe": True}
