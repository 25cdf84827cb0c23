"""The algorithm checkpoint mapping: a :class:`State` to a checkpoint body and back.

An island publishes its full state as the ``state`` map of a ``checkpoint`` message (see
:data:`archipel.shared.bus.messages.STATE`) and resumes from one; ``replay --verify``
restarts a re-execution from one. The mapping keeps the exact bit generator state, so a
restored island continues its random stream bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from archipel.shared.bus.codec import Message
from archipel.shared.bus.messages import STATE
from archipel.shared.bus.schema import DecodeError
from archipel.shared.moea.base import State
from archipel.shared.moea.population import Population
from archipel.shared.moea.survival import Normalisation

__all__ = ["state_from_body", "state_to_body"]

_BIT_GENERATORS: dict[str, Callable[[], np.random.BitGenerator]] = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
}


def _f8(a: np.ndarray | None) -> np.ndarray | None:
    """A contiguous float64 array for the wire (None stays None)."""
    return None if a is None else np.ascontiguousarray(a, dtype=np.float64)


def state_to_body(state: State) -> dict[str, Any]:
    """The ``state`` map of a checkpoint message: population, counters, normalisation
    memory, means, pc and the exact bit generator state."""
    rng = state.rng.bit_generator.state
    if rng.get("bit_generator") not in _BIT_GENERATORS:
        raise ValueError(
            f"bit generator {rng.get('bit_generator')!r} cannot be checkpointed; "
            f"use one of {sorted(_BIT_GENERATORS)}"
        )
    p, m = state.pop, state.memory
    return {
        "pop": {"X": _f8(p.X), "F": _f8(p.F), "V": _f8(p.V), "CV": _f8(p.CV)},
        "gen": int(state.gen),
        "n_eval": int(state.n_eval),
        "memory": {
            "ideal": _f8(m.ideal),
            "worst": _f8(m.worst),
            "extremes": _f8(m.extremes),
            "nadir": _f8(m.nadir),
        },
        "means": _f8(state.means),
        "prev_means": _f8(state.prev_means),
        "pc1": float(state.pc1),
        "pc2": float(state.pc2),
        "immigrants": int(state.immigrants),
        "rng": rng,
    }


def _copy(a: np.ndarray | None) -> np.ndarray | None:
    """A writable float64 copy of a decoded (read-only) array, like a live state's."""
    return None if a is None else np.array(a, dtype=np.float64)


def state_from_body(
    body: Message | Mapping[str, Any], problem_signs: np.ndarray | None = None
) -> State:
    """Rebuild the State of a checkpoint (a Message, a checkpoint body or its ``state`` map).

    The Generator continues the recorded stream bit for bit. With ``problem_signs``, the
    objective count and the recorded means are checked against the problem (ValueError).
    """
    if isinstance(body, Message):
        body = body.body
    if "state" in body and "pop" not in body:
        body = body["state"]
    try:
        s = STATE.validate(dict(body), path="state")
    except DecodeError as e:
        raise ValueError(f"not a checkpoint state: {e}") from e
    rng_state = s["rng"]
    name = rng_state.get("bit_generator") if isinstance(rng_state, dict) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(f"unsupported bit generator {name!r}; known {sorted(_BIT_GENERATORS)}")
    bg = _BIT_GENERATORS[name]()
    try:
        bg.state = rng_state
    except (ValueError, TypeError, KeyError, OverflowError) as e:
        raise ValueError(f"bad {name} state: {e}") from e
    p, m = s["pop"], s["memory"]
    pop = Population(_copy(p["X"]), _copy(p["F"]), _copy(p["V"]), _copy(p["CV"]))
    means = _copy(s["means"])
    if problem_signs is not None:
        signs = np.asarray(problem_signs, dtype=np.float64)
        if signs.shape != means.shape:
            raise ValueError(f"checkpoint has {means.size} objectives, the problem {signs.size}")
        if len(pop) and not np.allclose((pop.F * signs).mean(axis=0), means):
            raise ValueError("checkpoint means disagree with the population and problem signs")
    return State(
        pop=pop,
        gen=s["gen"],
        n_eval=s["n_eval"],
        memory=Normalisation(
            _copy(m["ideal"]), _copy(m["worst"]), _copy(m.get("extremes")), _copy(m.get("nadir"))
        ),
        means=means,
        prev_means=_copy(s["prev_means"]),
        pc1=s["pc1"],
        pc2=s["pc2"],
        immigrants=s["immigrants"],
        rng=np.random.Generator(bg),
    )
