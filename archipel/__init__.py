"""archipel: a distributed island-model many-objective optimiser.

The library lives in sub-packages: ``archipel.shared`` (scenario, problems, MOEA core, bus,
log), ``archipel.island``, ``archipel.coordinator``, ``archipel.experiment``; ``archipel.local``
composes a coordinator and island processes on this machine; the command line is
``archipel.cli`` (also ``python -m archipel``).
"""

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    """``__version__``, looked up when first asked for: importlib.metadata costs some 70 ms,
    which every command would pay before it can handle a Ctrl-C."""
    if name != "__version__":
        raise AttributeError(f"module 'archipel' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("archipel")
    except PackageNotFoundError:  # running from a source tree that is not installed
        v = "0+unknown"
    globals()["__version__"] = v
    return v
