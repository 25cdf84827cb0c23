"""archipel: what every process uses (scenario, problems, MOEA core, bus, log)."""
