"""Independent CPU references (Embree ray casting, raster ray marching) used to validate the GL path."""
