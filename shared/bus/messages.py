"""The message table of the bus: the body schema of every message kind, and its version.

:data:`SCHEMA` maps each kind to a :class:`~archipel.shared.bus.schema.Record`; the wire
codec validates every decoded body against it and the protocol document is rendered from it.
Adding, removing or retyping a field is a :data:`SCHEMA_VERSION` change.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from archipel.shared.bus.schema import (
    Arr,
    Bool,
    Field,
    Float,
    Int,
    ListOf,
    MapOf,
    Nullable,
    Record,
    Scalar,
    Str,
    Tree,
    Tup,
    optional,
    record,
)

__all__ = ["CONTROL_COMMANDS", "EVENTS", "SCHEMA", "SCHEMA_VERSION", "STATE"]

SCHEMA_VERSION = 3  # the `v` of every envelope

ID = Str(name=True)
COUNT = Int(0)
REAL = Float()
SHARE = Float(min=0.0, max=1.0)
F8 = "<f8"
I8 = "<i8"


def _block(rows: str, what: str) -> dict[str, Field]:
    """The X, F, V, CV arrays of a set of ``rows`` solutions, all finite."""
    return {
        "X": Field(Arr(F8, (rows, "n_var")), f"decision vectors of the {what}"),
        "F": Field(Arr(F8, (rows, "n_obj")), "objectives (minimised)"),
        "V": Field(Arr(F8, (rows, "n_con")), "per-constraint violations"),
        "CV": Field(Arr(F8, (rows,)), "total constraint violation"),
    }


def _front_rule(body: dict[str, Any]) -> str | None:
    """What is inconsistent in a front body (None: nothing)."""
    fresh = body["fresh"]
    if int(fresh.sum()) != len(body["X"]):
        return "the rows are not one per fresh member"
    if body["full"] and not fresh.all():
        return "a full front with members that are not fresh"
    if len(np.unique(body["ids"])) != len(body["ids"]):
        return "ids repeat"
    return None


def _stats_rule(body: dict[str, Any]) -> str | None:
    """What is inconsistent across the rows of a stats body (None: nothing)."""
    gen = body["gen"]
    if gen.size == 0:
        return "no rows"
    if gen.size > 1 and (np.diff(gen) < 0).any():
        return "gen decreases"
    if int(body["consumed_n"].sum()) != len(body["consumed"]):
        return "consumed_n does not sum to the length of consumed"
    return None


CONTROL_COMMANDS = ("pause", "resume", "stop", "set", "checkpoint", "front")
EVENTS = ("joined", "left", "failed", "terminated", "respawned", "note")

STATE = record(
    "The algorithm state as island.checkpoint.state_to_body writes it.",
    pop=(
        record("the population", **_block("N", "population")),
        "the population (N rows)",
    ),
    gen=(COUNT, "generation of the state"),
    n_eval=(COUNT, "evaluations so far"),
    memory=(
        record(
            "NSGA-III normalisation memory; not finite-checked (ideal starts at +inf)",
            ideal=(Arr(F8, ("n_obj",), finite=False), "cumulative ideal point"),
            worst=(Arr(F8, ("n_obj",), finite=False), "cumulative worst point"),
            extremes=(Nullable(Arr(F8, ("n_obj", "n_obj"), finite=False)), "extreme points"),
            nadir=(Nullable(Arr(F8, ("n_obj",), finite=False)), "nadir of the last update"),
        ),
        "NSGA-III normalisation memory (ideal may be +inf, so not finite-checked)",
    ),
    means=(Arr(F8, ("n_obj",)), "reported objective means of the population"),
    prev_means=(
        Nullable(Arr(F8, ("n_obj",))),
        "the previous generation's formula (10) means (normalised or reported, per pc_means)",
    ),
    pc1=(REAL, "crossover probability of the threat segments last used"),
    pc2=(REAL, "crossover probability of the other segments last used"),
    immigrants=(COUNT, "immigrants offered to the last survival"),
    rng=(Tree(), "numpy `bit_generator.state` (PCG64 or PCG64DXSM; 128-bit ints)"),
)

SCHEMA: dict[str, Record] = {
    "stats": record(
        "An island's reports of one or more consecutive generations (island/<id>/stats), "
        "column-wise: row i of every `g`-row array is one generation.",
        rule=_stats_rule,
        rule_doc="At least one row; `gen` does not decrease; `consumed_n` sums to the length "
        "of `consumed`.",
        island=(ID, "island id"),
        gen=(Arr(I8, ("g",), min=0), "generation just completed, per row"),
        evaluations=(Arr(I8, ("g",), min=0), "evaluations so far"),
        means=(Arr(F8, ("g", "n_obj")), "population means of the reported objectives"),
        pc1=(Arr(F8, ("g",)), "crossover probability of the threat segments"),
        pc2=(Arr(F8, ("g",)), "crossover probability of the other segments"),
        feasible_share=(Arr(F8, ("g",), min=0.0, max=1.0), "share of feasible individuals"),
        front_size=(Arr(I8, ("g",), min=0), "size of the first front"),
        hv=(Arr(F8, ("g",)), "normalised hypervolume of the feasible first front"),
        population=(Arr(I8, ("g",), min=0), "population size"),
        immigrants=(Arr(I8, ("g",), min=0), "immigrants offered to this generation's survival"),
        age=(
            Arr(F8, ("g",), min=0.0),
            "seconds between each row's generation and the message's send time",
        ),
        consumed_n=(Arr(I8, ("g",), min=0), "immigrant batches each row's generation consumed"),
        consumed=(
            ListOf(Tup((ID, COUNT))),
            "the consumed batches of all rows, row after row, [src, batch], in the order used",
        ),
        paused=(Bool(), "the island is paused (a paused island's rows are heartbeats)"),
        dropped=optional(
            MapOf(COUNT),
            "what this island dropped so far, by reason: bus messages; migrant batches from "
            "islands that are not its in-neighbours (not_a_neighbour); immigrant rows its "
            "re-evaluation refuted (immigrant_<reason>)",
        ),
        pc_means=optional(
            Arr(F8, ("g", 2, "n_obj"), finite=False),
            "with pc_scope = global: the weighted means (current, previous) the dynamic "
            "crossover of each row's generation used, so the log alone re-executes it; a row "
            "of NaN: the island's own means",
        ),
        pc_basis=optional(
            Arr(F8, ("g", "n_obj"), finite=False),
            "with pc_scope = global: each row's population formula (10) means (normalised by "
            "its own ideal and nadir, or reported with pc_means = raw) for the other islands; "
            "a row of NaN: none",
        ),
    ),
    "front": record(
        "An island's non-dominated set (island/<id>/front), as a change to the island's "
        "previous front of the same stream: its members' ids in order, and the rows of the "
        "members that front did not hold (archipel.shared.bus.fronts rebuilds it).",
        rule=_front_rule,
        rule_doc="One row per fresh member; a full front has every member fresh; ids are unique.",
        island=(ID, "island id"),
        gen=(COUNT, "generation"),
        stream=(COUNT, "the island process's front stream (member ids are of one stream)"),
        seq=(COUNT, "the stream's front number: 0, 1, 2, ... (a receiver notices a gap)"),
        full=(
            Bool(),
            "every member's row is here (the stream's first front, every "
            "FULL_EVERY-th, and on a `front` control command): a receiver resynchronises",
        ),
        ids=(Arr(I8, ("k",), min=0), "the members' ids, in the front's order"),
        fresh=(
            Arr("|b1", ("k",)),
            "the members whose row follows (the others are the "
            "previous front's members of that id)",
        ),
        **_block("a", "fresh members, in the front's order"),
    ),
    "migrants": record(
        "A batch of elites (migrants/<src>/<dst>).",
        src=(ID, "sending island"),
        dst=(ID, "receiving island"),
        batch=(COUNT, "batch id, increasing per src"),
        gen=(COUNT, "the sender's generation"),
        **_block("k", "migrants"),
    ),
    "checkpoint": record(
        "An island's full state (island/<id>/checkpoint); restore with state_from_body.",
        island=(ID, "island id"),
        gen=(COUNT, "generation"),
        reason=(Str(), 'why: "request", "periodic", "final", ...'),
        state=(STATE, "the algorithm state"),
    ),
    "control": record(
        "A coordinator command to the islands (control).",
        seq=(COUNT, "coordinator command number, increasing"),
        command=(Str(CONTROL_COMMANDS), "what to do"),
        args=(MapOf(Scalar()), "arguments (for set: name -> value)"),
        target=optional(Nullable(ListOf(ID)), "islands addressed; absent or nil: all"),
    ),
    "topology": record(
        "Members and migration edges (topology).",
        version=(COUNT, "increasing topology version"),
        members=(ListOf(ID), "current islands"),
        edges=(ListOf(Tup((ID, ID))), "migration edges [src, dst]"),
        migration=(
            record(
                "migration settings",
                interval=(Int(1), "generations between emigrations"),
                size=(COUNT, "individuals per batch"),
                mode=(Str(("async", "sync")), "async, or sync (epoch barriers)"),
                policy=optional(Str(), "selection/replacement policy name"),
            ),
            "migration settings",
        ),
    ),
    "events": record(
        "Something happened to the run (events).",
        event=(Str(EVENTS), "what"),
        island=optional(Nullable(ID), "the island concerned, if any"),
        reason=(Str(), "why, for people"),
        details=(MapOf(Tree()), "anything else"),
    ),
    "coordinator_front": record(
        "The merged archive (coordinator/front).",
        version=(COUNT, "increasing archive version"),
        **_block("k", "archive"),
        contributors=(ListOf(ID), "islands whose solutions are in the archive"),
    ),
    "config": record(
        "The run configuration (reply on config).",
        run=(ID, "run name"),
        config=(MapOf(Tree()), "the run configuration"),
        scenario=optional(Str(max_len=4 * 2**20), "the scenario file text (TOML)"),
    ),
    "status": record(
        "Run status (reply on coordinator/status).",
        run=(ID, "run name"),
        status=(MapOf(Tree()), "run state, islands, archive summary"),
    ),
    "command": record(
        "A CLI request (query payload on coordinator/command).",
        command=(Str(CONTROL_COMMANDS), "what to do"),
        args=(MapOf(Scalar()), "arguments"),
        target=optional(Nullable(ListOf(ID)), "islands addressed; absent or nil: all"),
    ),
    "command_reply": record(
        "The coordinator's answer to a command (reply on coordinator/command).",
        ok=(Bool(), "accepted"),
        message=(Str(), "for people"),
        seq=optional(Nullable(COUNT), "the control seq issued, if any"),
    ),
    "join": record(
        "An island process asks for ids (query payload on coordinator/join).",
        host=(Str(max_len=255), "host name"),
        pid=(COUNT, "process id"),
        count=(Int(1, 4096), "how many islands it will run"),
    ),
    "join_reply": record(
        "The ids assigned (reply on coordinator/join).",
        run=(ID, "run name"),
        ids=(ListOf(ID), "assigned island ids"),
    ),
}
