#version 430
// Writes face id + 1 into the R32UI index map (0 = background) and counts every fragment of the
// face, occluded or not, into totals[id]. No early fragment tests: the shader has a side effect,
// so it runs for every rasterised fragment and the depth test comes after it.
uniform uint u_id_base;  // id of the draw's first face (already + 1)
layout(std430, binding = 0) buffer Totals { uint totals[]; };
out uint out_id;

void main() {
    uint id = u_id_base + uint(gl_PrimitiveID);
    atomicAdd(totals[id], 1u);
    out_id = id;
}
