"""The built-in scenarios shipped in the package, and the one resolver every command uses:
a built-in name (``paper``) or a path -> the scenario file."""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from archipel.shared.errors import InputError
from archipel.shared.scenario.load import load_scenario

PACKAGE = "archipel.scenarios"
SUFFIX = ".toml"


@dataclass(frozen=True)
class BuiltinScenario:
    """A scenario file of the package: its name (the file's stem), path and description."""

    name: str
    path: Path
    description: str


def _folder() -> Path:
    """The packaged scenarios' folder (the package is installed as files, never zipped)."""
    return Path(str(files(PACKAGE)))


def builtin_names() -> list[str]:
    """The names of the built-in scenarios, sorted."""
    return sorted(p.stem for p in _folder().glob(f"*{SUFFIX}"))


def builtin_scenarios() -> list[BuiltinScenario]:
    """Every built-in scenario with the description its file gives (validated on load)."""
    out = []
    for name in builtin_names():
        path = _folder() / f"{name}{SUFFIX}"
        out.append(BuiltinScenario(name, path, load_scenario(path).description))
    return out


def resolve_scenario(value: str | os.PathLike[str]) -> Path:
    """The file ``value`` names: an existing file as given, else a built-in name's packaged
    file, else ``value`` as a path (the loader says when it is missing). A bare word that is
    neither a file nor a built-in name raises InputError listing the built-in names."""
    path = Path(value)
    if path.is_file():
        return path
    text = os.fspath(value)
    if text in builtin_names():
        return _folder() / f"{text}{SUFFIX}"
    if os.sep not in text and "/" not in text and not path.suffix:
        raise InputError(
            f"unknown scenario {text!r}: the built-in ones are {', '.join(builtin_names())} "
            f"(or give the path of a {SUFFIX} file)"
        )
    return path
