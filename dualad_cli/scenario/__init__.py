"""Scenarios: the data model, the JSON log format, the built-in suite and the importers."""
