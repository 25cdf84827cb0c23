"""The island process: evolve loop, migration policies, control, checkpoint."""
