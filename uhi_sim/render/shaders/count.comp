#version 430
// Visible pixels per face id: one invocation per RUN pixels along a row of the index map, an atomic
// add into visible[id] per pixel (background 0 skipped; in the finer view, only the refined faces).
// Replaces reading the map back and np.bincount on the CPU. RUN pixels per invocation instead of one
// halve the pass on llvmpipe (fewer invocations to schedule); on a GPU it still leaves millions.
#define RUN 4
layout(local_size_x = 16, local_size_y = 16) in;
layout(r32ui, binding = 0) readonly uniform uimage2D u_ids;
layout(std430, binding = 2) buffer Visible { uint visible[]; };
// in the finer view only the refined faces' counts are used: only theirs are counted
layout(std430, binding = 7) readonly buffer Wanted { uint wanted[]; };  // bit per slot
uniform uint u_use_wanted;
uniform ivec2 u_size;

void main() {
    int y = int(gl_GlobalInvocationID.y);
    int x0 = int(gl_GlobalInvocationID.x) * RUN;
    if (y >= u_size.y) return;
    int x1 = min(x0 + RUN, u_size.x);
    for (int x = x0; x < x1; ++x) {
        uint id = imageLoad(u_ids, ivec2(x, y)).x;
        if (id != 0u && (u_use_wanted == 0u || (wanted[id >> 5] & (1u << (id & 31u))) != 0u))
            atomicAdd(visible[id], 1u);
    }
}
