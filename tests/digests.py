"""Digests of a run's NetCDF files: every variable's values, dims, dtype and attributes, and every
global attribute, except those that name the software version or a machine's paths.

``python tests/digests.py OUTPUT_DIR [OUTPUT_DIR ...] > tests/data/run_digests.json`` records them;
``tests/test_unchanged.py`` compares a fresh demo run with the record.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

#: global attributes left out: the version (``software``, ``source``; the input hash and the scene
#: digest cover it too)
SKIP_ATTRS = {"software", "source", "input_hash", "scene_digest"}
#: global attributes that hold file paths: compared by file name only
PATH_ATTRS = {"tree_files", "canopy_raster"}


def _value(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def file_digests(path: Path) -> dict:
    """{"attrs": {name: value}, "variables": {name: sha256}} of one NetCDF file (read raw: no
    CF decoding, so the digest covers the bytes as stored)."""
    with xr.open_dataset(path, decode_cf=False, mask_and_scale=False) as ds:
        attrs = {}
        for k, v in sorted(ds.attrs.items()):
            if k in SKIP_ATTRS:
                continue
            if k in PATH_ATTRS:
                v = ", ".join(Path(p).name for p in str(v).split(", "))
            attrs[k] = _value(v)
        variables = {}
        for name in sorted(ds.variables):
            var = ds.variables[name]
            h = hashlib.sha256()
            h.update(json.dumps([list(var.dims), str(var.dtype),
                                 {k: _value(v) for k, v in sorted(var.attrs.items())}], default=str).encode())
            h.update(np.ascontiguousarray(var.values).tobytes())
            variables[name] = h.hexdigest()
    return {"attrs": attrs, "variables": variables}


def folder_digests(folder: Path) -> dict:
    """{file name: :func:`file_digests`} for every ``*.nc`` in ``folder``."""
    return {p.name: file_digests(p) for p in sorted(Path(folder).glob("*.nc"))}


if __name__ == "__main__":
    print(json.dumps({Path(d).name: folder_digests(Path(d)) for d in sys.argv[1:]}, indent=1, sort_keys=True))
