#version 430
// As sunview.frag, for instanced draws: id = base + instance * faces_per_instance + gl_PrimitiveID
// (gl_PrimitiveID restarts at 0 for every instance).
layout(std430, binding = 0) buffer Totals { uint totals[]; };
flat in uint v_id_base;
out uint out_id;

void main() {
    uint id = v_id_base + uint(gl_PrimitiveID);
    atomicAdd(totals[id], 1u);
    out_id = id;
}
