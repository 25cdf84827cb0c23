"""The `archipel` command line: one thin module per command, the only place that imports click."""
