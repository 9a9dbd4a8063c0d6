"""GIS inputs: buildings, OSM, heights, rasters, DSMs, CityJSON, meshes, trees, roads, tracks."""
