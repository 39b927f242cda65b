# uhi-sim thermal demo: the demo block's surfaces through three warm clear days, each tree plan's
# surface temperatures, and two people's radiometers at 1.1 m (data/demo/, made by `python -m uhi_sim.demo`).
# The weather is a synthetic design month (data/demo/weather.epw): clear sky, 18-28 degC, not a measurement.
name: demo-heat
dsm: ../data/demo/dsm.tif
landcover: ../data/demo/landcover.tif      # UMEP codes: 1 paved, 2 buildings, 5 grass

period:
  start: 2026-06-15T00:00:00Z
  end: 2026-06-18T00:00:00Z
  step: 1h

irradiance:
  model: weather
  file: ../data/demo/weather.epw            # DNI, DHI, air temperature, humidity, wind

configurations:
  - name: baseline
  - name: park
    obj: [../data/demo/park.obj]
  - name: street
    obj: [../data/demo/street.obj]

# the surfaces' energy balance (and what it needs: direct, sky, reflected, longwave)
effects: [surface_temperature]
thermal:
  spinup_days: 3          # days stepped before the period so that the materials forget their start

render:
  pixel_size: 0.5

output:
  dir: ../outputs/demo-heat
  daily: true             # daily means and maxima (dimension day)
  points:                 # time series at 1.1 m above the ground (x, y in the DSM's CRS, EPSG:27700)
    - {name: street, x: 530100.0, y: 181132.5}   # middle of the east-west street canyon
    - {name: park, x: 530040.0, y: 181040.0}     # in the south-west park

ranking:
  areas:
    street: ../data/demo/street_area.geojson
    park: ../data/demo/park_area.geojson
