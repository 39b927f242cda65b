#version 430
// Centroid probes for faces too small to cover a pixel centre: one point per face, pushed toward
// the sun by a slope-scaled bias so that the face's own surface does not occlude it. Faces whose
// fragment count so far is u_probe_below or more are skipped (clipped away): their sunlit fraction
// comes from the index map, so probing them would only cost time.
layout(std430, binding = 0) readonly buffer Totals { uint totals[]; };
uniform mat4 u_view_proj;
uniform vec3 u_sun;        // unit vector toward the sun
uniform float u_pixel;     // [m] pixel size
uniform uint u_probe_below;
in vec3 in_centroid;       // [m], recentred
in vec3 in_normal;
in uint in_slot;           // face id (+ 1)
flat out uint v_slot;

void main() {
    float c = dot(in_normal, u_sun);
    float cc = max(c, 0.05);
    float slope = sqrt(max(1.0 - cc * cc, 0.0)) / cc;
    vec3 p = in_centroid + u_sun * (u_pixel * (1.0 + slope));
    gl_Position = u_view_proj * vec4(p, 1.0);
    // back faces are dropped (clipped away): they get no sun anyway
    if (c <= 0.0 || totals[in_slot] >= u_probe_below) gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
    gl_PointSize = 1.0;
    v_slot = in_slot;
}
