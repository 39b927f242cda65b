# The demo run with its tree plans given as positions + one model, drawn with instancing, and the
# time-major loop that draws the DSM once per sun position for all configurations.
# Same scene as configs/demo.yaml (data/demo/, made by `python -m uhi_sim.demo`).
name: demo-instanced
dsm: ../data/demo/dsm.tif
period:
  start: 2026-06-15T00:00:00Z
  end: 2026-06-22T00:00:00Z
  step: 1h
configurations:
  - name: baseline
  - name: park
    trees:
      positions: ../data/demo/park_trees.csv     # x, y, z, height [m], rotation [deg] per tree
      model: ../data/trees/kenney/tree.obj       # Y-up model, scaled by height / model height
      up: y
  - name: street
    trees:
      positions: ../data/demo/street_trees.csv
      model: ../data/trees/kenney/tree.obj
render:
  pixel_size: 0.5          # [m]
  strategy: instanced      # orphan | subdata | reload | instanced
  order: time-major        # configuration-major (Algorithm 2) | time-major (Algorithm 1)
  share_static: true       # time-major only: the DSM drawn once per sun position
output:
  dir: ../outputs/demo-instanced
