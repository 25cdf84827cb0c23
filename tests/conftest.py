"""Fixtures shared by the test modules: the processes of a test and a namespace cluster.

Both kill every process group they started and reap every child at teardown, also when the
test fails. The plain helpers they are built on (and that tests call) are in tests/support/.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from support.cluster import Cluster, running_cluster
from support.processes import Procs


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
