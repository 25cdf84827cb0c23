"""Archive merge, termination, control service, local launcher and the CLI."""
