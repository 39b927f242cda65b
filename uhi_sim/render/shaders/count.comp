#version 430
// Visible pixels per face id: one invocation per pixel of the index map, an atomic add into
// visible[id] (background 0 skipped). Replaces reading the map back and np.bincount on the CPU.
layout(local_size_x = 16, local_size_y = 16) in;
layout(r32ui, binding = 0) readonly uniform uimage2D u_ids;
layout(std430, binding = 2) buffer Visible { uint visible[]; };
uniform ivec2 u_size;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (p.x >= u_size.x || p.y >= u_size.y) return;
    uint id = imageLoad(u_ids, p).x;
    if (id != 0u) atomicAdd(visible[id], 1u);
}
