#version 430
// Visible pixels per face id: one invocation per RUN pixels along a row of the index map, one atomic
// add into visible[id] per run of equal ids (background 0 skipped; in the finer view, only the refined
// faces). Replaces reading the map back and np.bincount on the CPU. Neighbouring pixels often show
// the same face: on the 1 km bench city at 0.3 m a run is 1.7-2.0 pixels, so half the atomics go.
// Runs and 16 pixels per invocation (instead of 4 and an atomic each) cut the pass on llvmpipe by a
// third (0.19 -> 0.13 s per frame there); on a GPU a 4096 x 4096 tile still has a million invocations.
#define RUN 16
layout(local_size_x = 16, local_size_y = 16) in;
layout(r32ui, binding = 0) readonly uniform uimage2D u_ids;
layout(std430, binding = 2) buffer Visible { uint visible[]; };
// in the finer view only the refined faces' counts are used: only theirs are counted
layout(std430, binding = 7) readonly buffer Wanted { uint wanted[]; };  // bit per slot
uniform uint u_use_wanted;
uniform ivec2 u_size;

bool counted(uint id) {
    return id != 0u && (u_use_wanted == 0u || (wanted[id >> 5] & (1u << (id & 31u))) != 0u);
}

void main() {
    int y = int(gl_GlobalInvocationID.y);
    int x0 = int(gl_GlobalInvocationID.x) * RUN;
    if (y >= u_size.y) return;
    int x1 = min(x0 + RUN, u_size.x);
    // neighbouring pixels mostly show the same face: one atomic per run of equal ids
    uint run_id = 0u, run = 0u;
    for (int x = x0; x < x1; ++x) {
        uint id = imageLoad(u_ids, ivec2(x, y)).x;
        if (id == run_id) {
            ++run;
        } else {
            if (counted(run_id)) atomicAdd(visible[run_id], run);
            run_id = id;
            run = 1u;
        }
    }
    if (counted(run_id)) atomicAdd(visible[run_id], run);
}
