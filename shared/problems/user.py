"""A user's problem by reference, ``MODULE:ATTR``: loaded here, described in a run
configuration and rebuilt (and checked to be the same code) in every island process.

ATTR names an instance, a class or a factory in MODULE; a class or a factory is called with
the problem arguments as keyword arguments. The run configuration carries the reference, the
arguments and a fingerprint: the sha256 of the module's source file(s) and the canonical
arguments, so an island whose copy of the module differs refuses to join.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from archipel.shared.errors import InputError
from archipel.shared.problems.base import Problem
from archipel.shared.problems.checked import CheckedProblem, ProblemError, as_problem

__all__ = [
    "ProblemModuleError",
    "fingerprint",
    "load_problem",
    "parse_ref",
    "python_problem_config",
    "python_problem_from_config",
]


class ProblemModuleError(ProblemError, ValueError):
    """The problem module of a run cannot be used here: not importable, or not the same."""


def parse_ref(ref: str) -> tuple[str, str]:
    """(module, attribute) of ``MODULE:ATTR``; InputError when it is not of that form."""
    module, sep, attr = str(ref).strip().partition(":")
    if not sep or not module or not attr:
        raise InputError(f"--problem: {ref!r} is not MODULE:ATTR (e.g. mymodule:MyProblem)")
    return module, attr


def _import(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ProblemModuleError(
            f"problem module {module!r} is not importable here ({e}); install it or put it "
            "on PYTHONPATH"
        ) from None
    except Exception as e:  # noqa: BLE001 - a module that fails on import, said in one line
        text = " ".join(str(e).split())
        raise ProblemModuleError(
            f"problem module {module!r} raised {type(e).__name__} on import: {text}"
        ) from None


def _source_files(mod: Any) -> list[Path]:
    """The source files a module's behaviour comes from: its file, or a package's .py files."""
    paths = getattr(mod, "__path__", None)
    if paths:
        return sorted(p for d in paths for p in Path(d).rglob("*.py"))
    f = getattr(mod, "__file__", None)
    return [Path(f)] if f else []


def canonical_args(args: dict[str, Any]) -> str:
    """The problem arguments as canonical JSON (sorted keys); InputError if not plain data."""
    try:
        return json.dumps(args, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputError(f"--problem-arg: the arguments must be plain JSON data ({e})") from None


def fingerprint(module: str, args: dict[str, Any]) -> str:
    """sha256 (hex) of the module's source file(s) and the canonical arguments."""
    mod = sys.modules.get(module) or _import(module)
    h = hashlib.sha256()
    root = Path(getattr(mod, "__path__", [None])[0] or Path(mod.__file__ or ".").parent)
    for f in _source_files(mod):
        h.update(str(f.relative_to(root) if f.is_relative_to(root) else f.name).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    h.update(canonical_args(args).encode())
    return h.hexdigest()


def load_problem(ref: str, args: dict[str, Any]) -> Problem:
    """The problem ``MODULE:ATTR`` names, as an internal (checked) Problem."""
    module, attr = parse_ref(ref)
    obj: Any = _import(module)
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ProblemModuleError(f"problem module {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    args = dict(args or {})
    if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "evaluate")):
        try:
            obj = obj(**args)
        except Exception as e:  # noqa: BLE001 - the user's constructor, said in one line
            text = " ".join(str(e).split())
            raise ProblemError(
                f"problem {ref!r}: {attr}(**args) raised {type(e).__name__}: {text}"
            ) from None
    elif args:
        raise ProblemError(
            f"problem {ref!r}: {attr} is an instance; --problem-arg needs a class or a factory"
        )
    return as_problem(obj, name=attr.rsplit(".", 1)[-1])


def python_problem_config(ref: str, args: dict[str, Any]) -> dict[str, Any]:
    """Describe a user problem for a run configuration: reference, arguments, fingerprint."""
    module, _ = parse_ref(ref)
    args = json.loads(canonical_args(dict(args or {})))
    return {"kind": "python", "ref": ref, "args": args, "fingerprint": fingerprint(module, args)}


def python_problem_from_config(cfg: dict[str, Any]) -> Problem:
    """Rebuild a user problem from its description: the module must import here and have the
    fingerprint of the run; a generation-0 hypervolume box in the description is applied."""
    ref, args = cfg.get("ref"), cfg.get("args") or {}
    if not isinstance(ref, str) or not isinstance(args, dict):
        raise ValueError("problem: a python problem needs 'ref' (MODULE:ATTR) and 'args' (a map)")
    module, _ = parse_ref(ref)
    here, there = fingerprint(module, args), cfg.get("fingerprint")
    if here != there:
        raise ProblemModuleError(
            f"problem module {module!r} differs from the coordinator's (fingerprint "
            f"{here[:12]}... here, {str(there)[:12]}... in the run)"
        )
    problem = load_problem(ref, args)
    box = cfg.get("hv_box")
    if isinstance(problem, CheckedProblem) and isinstance(box, dict):
        problem.set_hv_box(box["ideal"], box["reference"], source=box["source"], internal=True)
    return problem
