"""Searches over scenarios: scenario spaces and the worst-case search."""
