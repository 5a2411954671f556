"""Importers of real driving logs into the dualad JSON log format."""
