"""A run's merged front is the merge of every front its islands sent: nothing is lost
between the islands' statistics and fronts on the bus and the coordinator's archive."""

from __future__ import annotations

import numpy as np
from support.processes import Procs, finish
from support.runs import DTLZ, load_front

from archipel.shared.log.reader import read_log
from archipel.shared.moea.ranking import constrained_nondominated


def test_the_merged_front_is_the_first_front_of_everything_the_islands_sent(procs: Procs, tmp_path):
    out = tmp_path / "run"
    args = ["run", *DTLZ, "--islands", "2", "--generations", "40", "--population", "12",
            "--front-every", "3", "--archive-size", "100000"]  # fmt: skip
    args += ["--out", str(out), "--quiet"]
    p = procs.start(args)
    assert finish(procs, p, timeout=180) == 0, procs.output(p)
    X, F, CV, gens = [], [], [], set()
    for r in read_log(out / "bus.mcap").records():
        m = r.message
        if m is not None and m.kind == "front":  # a delta's fresh rows: every member once
            X.append(m.body["X"]), F.append(m.body["F"]), CV.append(m.body["CV"])
        if m is not None and m.kind == "stats":
            gens.update((m.body["island"], int(g)) for g in m.body["gen"])
    assert gens == {(i, g) for i in "01" for g in range(41)}  # every generation reported
    X, F, CV = np.concatenate(X), np.concatenate(F), np.concatenate(CV)
    _, first = np.unique(X, axis=0, return_index=True)
    keep = np.sort(first)
    keep = keep[constrained_nondominated(F[keep], CV[keep])]
    want = {row.tobytes() for row in X[keep]}
    merged = load_front(out / "front.json")
    got = {row.tobytes() for row in np.ascontiguousarray(merged.X, dtype=np.float64)}
    assert len(want) > 12 and got == want
