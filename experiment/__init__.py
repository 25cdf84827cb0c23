"""The paper's experiment protocol (Section 5): run matrix, parallel runner, statistics, report."""
