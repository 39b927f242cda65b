# uhi-sim demo run: the bundled 200 x 200 m demo block (data/demo/, made by `python -m uhi_sim.demo`).
# Relative paths resolve against this file's folder (configs/).

# Run name, used in the output files and the ranking.
name: demo

# Digital surface model (GeoTIFF, projected CRS in metres). Its grid is the output grid.
dsm: ../data/demo/dsm.tif

# Simulated period (UTC, ISO 8601). The sun is sampled every `step` from `start` up to `end`.
period:
  start: 2026-06-15T00:00:00Z   # first time step
  end: 2026-06-22T00:00:00Z     # end of the period (one week around midsummer)
  step: 1h                      # time step between sun positions

# Tree configurations to compare. Each one adds its OBJ meshes (in the DSM's CRS, z up, metres)
# to the DSM. A configuration without `obj` is the bare DSM.
configurations:
  - name: baseline                    # no trees: the reference
  - name: park
    obj: [../data/demo/park.obj]      # 30 trees scattered in the south-west park
  - name: street
    obj: [../data/demo/street.obj]    # 20 trees along both pavements of the east-west street

# Sun-view rendering.
render:
  pixel_size: 0.5   # [m] edge of a render pixel in the sun's view (finer than the 1 m DSM)

# Where the results (NetCDF per configuration, ranking) are written.
output:
  dir: ../outputs/demo

# Besides the mean over every cell, rank the configurations over areas of interest (polygons in any
# vector file in its own CRS, a path or {path: plan.gpkg, layer: park}, or a mask raster
# on the DSM's grid): ranking_street.csv, ranking_park.csv.
ranking:
  areas:
    street: ../data/demo/street_area.geojson   # the east-west street canyon
    park: ../data/demo/park_area.geojson       # the park in the south-west

# Physical effects (default: [direct]). Each extra effect costs renders only when the scene needs it;
# `uhi-sim plan configs/demo.yaml` prints the passes and an estimated time without running them.
# effects: [direct, transmission, sky, global]
# transmissivity:             # effect 'transmission' (SOLWEIG defaults)
#   leaf_on: 0.03             # [1] canopy transmissivity in leaf
#   leaf_off: 0.5             # [1] out of leaf
#   first_leaf_day: 100       # [day of year] leaves on after this day ...
#   last_leaf_day: 300        # ... and before this one
#   trunk_materials: [dirt, tree, trunk, bark, wood]   # opaque OBJ materials (Kenney tree: 'dirt')
# sky:
#   directions: 145           # hemisphere directions for the sky view factor (accuracy knob)
# irradiance:                 # where DNI and DHI come from
#   model: clearsky           # 'clearsky' (pvlib Ineichen) or 'weather' with file: <station>.epw
