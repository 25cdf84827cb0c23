"""archipel: a distributed island-model many-objective optimiser.

The library lives in sub-packages: ``archipel.shared`` (scenario, problems, MOEA core, bus,
log), ``archipel.island``, ``archipel.coordinator``, ``archipel.experiment``; ``archipel.local``
composes a coordinator and island processes on this machine; the command line is
``archipel.cli`` (also ``python -m archipel``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("archipel")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
