#version 430
// Writes face id + 1 into the R32UI index map (0 = background) and counts every fragment of the
// face, occluded or not, into totals[id]. No early fragment tests: the shader has a side effect,
// so it runs for every rasterised fragment and the depth test comes after it.
//
// Faces seen from behind (n.s <= 0, gl_FrontFacing false: the view looks along -s through a
// right-handed pair of image axes, and faces are counter-clockwise seen from their normal side) are
// pushed back by u_back_bias in depth, so a sun-facing face wins the depth tie against a
// coincident back face (double-sided leaves, a wall's two sides): it is the surface the sun sees.
// Fragments of faces edge-on to the sun (depth changing faster than u_edge_on per pixel) are sent
// to the far plane: float32 rounding gives such a face a sliver of area, either winding and depths
// extrapolated far off the face, and it must not take a pixel from a face the sun does see (it
// still counts its fragments, so it gets no sun; its n.s is about 0 anyway).
uniform uint u_id_base;     // id of the draw's first face (already + 1)
flat in uint v_face;        // the face's index within the draw (from its provoking vertex)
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
out uint out_id;

void main() {
    uint id = u_id_base + v_face;
    if (u_count != 0u && (u_use_wanted == 0u || (wanted[id >> 5] & (1u << (id & 31u))) != 0u))
        atomicAdd(totals[id], 1u);
    float z = gl_FragCoord.z;
    gl_FragDepth = fwidth(z) > u_edge_on ? 1.0 : (gl_FrontFacing ? z : min(z + u_back_bias, 1.0));
    out_id = u_count != 0u ? id : 0u;
}
