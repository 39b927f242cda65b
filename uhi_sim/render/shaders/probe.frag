#version 430
// Early fragment tests: only probes that pass the depth test count.
layout(early_fragment_tests) in;
layout(std430, binding = 1) buffer Hits { uint hits[]; };
flat in uint v_slot;
out uint out_id;

void main() {
    atomicAdd(hits[v_slot], 1u);
    out_id = 0u;
}
