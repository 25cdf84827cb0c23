"""archipel: a distributed island-model many-objective optimiser.

The library lives in sub-packages: ``archipel.shared`` (scenario, problems, MOEA core, bus,
log), ``archipel.island``, ``archipel.coordinator``, ``archipel.experiment``; ``archipel.local``
composes a coordinator and island processes on this machine; the command line is
``archipel.cli`` (also ``python -m archipel``). The Python API is :func:`solve`,
:func:`run` and :class:`Result` (``archipel.api``), with adapters in ``archipel.problems``.
"""

__all__ = ["Result", "__version__", "run", "solve"]

_API = {"solve": "archipel.api", "run": "archipel.api", "Result": "archipel.result"}


def __getattr__(name: str) -> object:
    """``__version__`` and the API, looked up when first asked for: importlib.metadata costs
    some 70 ms and the API imports numpy and the optimiser, which every command would pay
    before it can handle a Ctrl-C."""
    if name in _API:
        import importlib

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    if name != "__version__":
        raise AttributeError(f"module 'archipel' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("archipel")
    except PackageNotFoundError:  # running from a source tree that is not installed
        v = "0+unknown"
    globals()["__version__"] = v
    return v
