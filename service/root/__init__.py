"""orthodem: orthotropic elastic solids with beam-bonded discrete elements.

The Python API (``orthodem.service.python_api``)::

    import orthodem
    study = orthodem.run({"specimen": {"arrangement": "regular", "size": 0.0033}})
    study.result["anisotropy"]

``run(spec)``, ``sweep(studies)``, ``calibrate(target)`` and ``specimen(spec)``
take dicts or the pydantic models of ``orthodem.schemas``. The subpackages are
``orthodem.kernels`` (Warp kernels), ``orthodem.schemas`` (the contract's
models) and ``orthodem.service`` (study driver, jobs, HTTP API, CLI).

This package's folder is ``service/root/`` in the repository (its top
level is fixed); the API is imported on first use, so that ``orthodem.paper``
and the subpackages load without it.
"""

__version__ = "0.1.0"
__all__ = ["run", "sweep", "calibrate", "specimen", "Study", "StudySet", "Calibration", "Specimen"]


def __getattr__(name: str):
    if name in __all__:
        from orthodem.service import python_api

        return getattr(python_api, name)
    raise AttributeError(f"module 'orthodem' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
