"""The folders an island run writes, claimed before it starts: the run folder (created,
writable, not a finished run's without --force, with room for the results and, when it
holds it, the log) locked for the run, and a bus log elsewhere checked the same way."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from archipel.coordinator.run_setup import RunSetup
from archipel.shared.disk_need import log_need, log_rate_warning, results_need
from archipel.shared.errors import InputError
from archipel.shared.out_folder import FolderLock, Need, check_room, claim, make_folder

__all__ = ["claim_run_folder", "log_rate_note"]


def _check_log_path(path: Path, needs: list[Need], force: bool) -> None:
    """A bus log outside the run folder: its folder can be made and written, the file is
    not there yet (unless ``force``), there is room for it."""
    make_folder(path.parent, "--record")
    if path.is_dir():
        raise InputError(f"--record {path}: is a folder")
    if path.exists() and not force:
        raise InputError(f"--record {path}: exists; --force overwrites it")
    if not os.access(path.parent, os.W_OK):
        raise InputError(f"--record {path}: its folder is not writable")
    check_room(path.parent, needs, "--record")


def claim_run_folder(
    setup: RunSetup, islands: int, *, force: bool, resuming: bool = False
) -> FolderLock:
    """Claim ``setup.out`` for a run on ``islands`` islands (see :func:`claim`); a resumed
    run continues a folder that holds its log, and its remaining length is not known; nor
    is that of a run with a wall-time limit, whose log is not estimated.
    InputError (one line naming the folder) when the run cannot write there."""
    p, cfg = setup.spec.problem, setup.config
    dims = (p.n_var, p.n_obj, len(p.constraint_names))
    gens = cfg.generations  # the most an island runs: its limit, or the evaluations' share
    if setup.rules.evaluations is not None:
        share = -(-setup.rules.evaluations // (islands * cfg.population))
        gens = min(gens, share) if gens > 0 else share
    if setup.rules.wall_time is not None:  # it may end the run long before: no estimate
        gens = 0
    fronts = gens // cfg.front_every + 2 if gens > 0 else 1 << 40
    archive = min(setup.archive_size, islands * cfg.population * fronts)  # what can reach it
    needs = [
        results_need(
            members=archive + islands * cfg.population,
            generations=gens,
            histories=islands + 2,
            dims=dims,
        )
    ]
    log: list[Need] = []
    if setup.record is not None and not resuming:
        log.append(
            log_need(
                islands=islands,
                population=cfg.population,
                generations=gens,
                dims=dims,
                front_every=cfg.front_every,
                checkpoint_every=cfg.checkpoint_every,
                migration=dict(cfg.migration),
            )
        )
    rec = setup.record
    inside = rec is not None and rec.parent.resolve() == setup.out.resolve()
    lock = claim(setup.out, force=force or resuming, needs=needs + (log if inside else []))
    try:
        if rec is not None and not inside:
            _check_log_path(rec, log, force or resuming)
    except BaseException:
        lock.release()
        raise
    return lock


def log_rate_note(setup: RunSetup, islands: int) -> str | None:
    """A warning for a recorded run whose log has no size estimate (a wall-time limit, or no
    limit) when the log, at the fastest expected rate, would fill its disk within the run's
    wall time; None otherwise (the claim refuses a generation-limited run that lacks room)."""
    cfg, rules, rec = setup.config, setup.rules, setup.record
    bounded = rules.wall_time is None and (cfg.generations > 0 or rules.evaluations is not None)
    if rec is None or bounded or not rec.parent.is_dir():
        return None
    p = setup.spec.problem
    return log_rate_warning(
        islands=islands,
        population=cfg.population,
        cores=os.cpu_count() or 1,
        dims=(p.n_var, p.n_obj, len(p.constraint_names)),
        front_every=cfg.front_every,
        checkpoint_every=cfg.checkpoint_every,
        migration=dict(cfg.migration),
        wall_time=rules.wall_time,
        free=shutil.disk_usage(rec.parent).free,
    )
