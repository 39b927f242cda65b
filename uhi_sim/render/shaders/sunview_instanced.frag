#version 430
// As sunview.frag (fragment counts, back faces pushed back by u_back_bias, edge-on fragments to the
// far plane), for instanced draws: id = base + instance * faces_per_instance + the model's face index
// (set in sunview_instanced.vert from the face's provoking vertex).
uniform float u_back_bias;  // [depth units] push of back-facing fragments
uniform float u_edge_on;    // [depth units per pixel] steeper than this: edge-on to the sun
layout(std430, binding = 0) buffer Totals { uint totals[]; };
// in the finer view only the refined faces' counts are used: only theirs are counted
layout(std430, binding = 7) readonly buffer Wanted { uint wanted[]; };  // bit per slot
uniform uint u_use_wanted;
// 0: the draw only occludes (trees in a run whose tree faces' values are not written): its
// fragments are not counted and it leaves 0 (background) in the index map, so neither the
// count pass nor the probes spend anything on it; its depths are written as for any face
uniform uint u_count;
flat in uint v_id;
out uint out_id;

void main() {
    uint id = v_id;
    if (u_count != 0u && (u_use_wanted == 0u || (wanted[id >> 5] & (1u << (id & 31u))) != 0u))
        atomicAdd(totals[id], 1u);
    float z = gl_FragCoord.z;
    gl_FragDepth = fwidth(z) > u_edge_on ? 1.0 : (gl_FrontFacing ? z : min(z + u_back_bias, 1.0));
    out_id = u_count != 0u ? id : 0u;
}
