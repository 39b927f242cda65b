#!/usr/bin/env bash
# Fetch (here, where pip reaches PyPI) the Python 3.12 wheels that the GPU machine's image lacks, into
# .whl/ (git-ignored through .git/info/exclude; carried to the device by `carry: [".whl"]`).
# The image already has numpy, scipy, pandas, xarray, matplotlib, click, tqdm, pyyaml, pytest and
# hypothesis. rasterio and netCDF4 (46 MB) are left out to stay under the device's 64 MiB tree:
# scripts/device_bench.sh runs only what reads no GeoTIFF and writes no NetCDF (the benches make their scenes).
set -euo pipefail
cd "$(dirname "$0")/.."
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
mkdir -p .whl
for spec in moderngl==5.13.0 glcontext==3.1.0 PyWavefront==1.3.3 embreex==4.4.0.post1 pvlib==0.16.1 \
            pydantic==2.14.4 pydantic_core==2.50.5 annotated-types==0.8.0 typing-inspection==0.4.5; do
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
        --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
        --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl "$spec"
done
du -sh .whl
