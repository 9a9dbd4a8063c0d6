"""Visibility maps: UAV positions + a grid + the seen options -> values (maps.visibility)."""
