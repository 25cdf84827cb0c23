"""Fixtures shared by the test modules: the processes of a test and a namespace cluster.

Both kill every process group they started and reap every child at teardown, also when the
test fails. The plain helpers they are built on (and that tests call) are in tests/support/.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.cluster import Cluster, running_cluster
from support.processes import Procs

# One run secret for every process the tests start (they inherit the environment), so
# coordinators, islands and ctl started by hand authenticate each other as an operator's
# would; a test of a process without it removes the variable from that process's env.
os.environ.setdefault("ARCHIPEL_SECRET", secrets.token_hex(32))


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    """``archipel`` commands of one test, each its own process group, output in tmp_path."""
    with Procs(tmp_path) as pr:
        yield pr


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    """Three namespace hosts: 10.77.0.1, .2 and .3 (the test is skipped where none can be
    built)."""
    with running_cluster(3, tmp_path) as c:
        yield c
