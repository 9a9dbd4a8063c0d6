"""Visibility maps: GeoTIFFs of where a target is seen from orbits, fleets, flown missions."""
