#version 430
// Sun view: orthographic projection along the sun direction (matrix built in float64 on the CPU).
// The face index rides on each face's provoking (last) vertex (render/buffers.py: provoking_layout):
// cheaper than gl_PrimitiveID in a software rasteriser's front end, the same value.
uniform mat4 u_view_proj;
in vec3 in_position;   // [m], recentred on the scene
in uint in_face;       // index of the face this vertex is the provoking vertex of, within the draw
flat out uint v_face;

void main() {
    gl_Position = u_view_proj * vec4(in_position, 1.0);
    v_face = in_face;
}
