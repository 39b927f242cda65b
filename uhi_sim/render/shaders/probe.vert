#version 430
// Probes for faces that cover no pixel centre: PROBE_POINTS points per face (one per instance), spread
// over the face in a symmetric pattern, so a sliver along a pixel row or column, which no pixel
// centre samples, is still sampled along its length. The depth buffer holds depths at pixel centres
// only, so each point is moved to the ray of its nearest pixel centre, staying in the face's plane
// (the plane's depth there is what a rasterised copy of the face would have had), then a hair toward
// the sun. A coplanar neighbour then ties (and passes, the test is <=), an occluder in front fails
// it, and no slope-scaled bias lets light leak through close occluders. The move along the sun is
// capped at MAX_SLIDE pixels for faces nearly edge-on to the sun. Faces with u_probe_below fragments or
// more in this view are skipped (their counts come from the index map; the geometry pass ran before
// this one); the default 1 probes exactly the faces without a fragment.
uniform mat4 u_view_proj;
uniform vec3 u_sun;        // unit vector toward the sun (s)
uniform vec3 u_axis_u;     // world displacement (normal to s) per metre along each image axis
uniform vec3 u_axis_w;
uniform vec2 u_pixel;      // [m] pixel size along the two image axes (their own coordinates)
uniform vec2 u_viewport;   // [px] tile width, height
uniform uint u_probe_below;
layout(std430, binding = 0) readonly buffer Totals { uint totals[]; };
in vec3 in_centroid;       // [m], recentred
in vec3 in_normal;
in vec3 in_e1;             // [m] v1 - v0
in vec3 in_e2;             // [m] v2 - v0
in uint in_slot;           // face id (+ 1)
flat out uint v_slot;

const float MAX_SLIDE = 16.0;  // [px of u] largest move along the sun direction
const float EPS = 0.02;        // [px of u] final push toward the sun
// barycentric weights of v1 and v2: the centroid, three points toward the corners, three toward
// the edge midpoints (mean = centroid, each stands for about a seventh of the face)
const vec2 PATTERN[7] = vec2[7](vec2(1.0 / 3.0, 1.0 / 3.0),
                                vec2(1.0 / 6.0, 1.0 / 6.0), vec2(2.0 / 3.0, 1.0 / 6.0), vec2(1.0 / 6.0, 2.0 / 3.0),
                                vec2(5.0 / 12.0, 5.0 / 12.0), vec2(1.0 / 6.0, 5.0 / 12.0), vec2(5.0 / 12.0, 1.0 / 6.0));

void main() {
    float c = dot(in_normal, u_sun);
    vec2 b = PATTERN[gl_InstanceID % 7];
    vec3 q = in_centroid + (b.x - 1.0 / 3.0) * in_e1 + (b.y - 1.0 / 3.0) * in_e2;
    vec4 clip = u_view_proj * vec4(q, 1.0);
    vec2 win = (clip.xy / clip.w * 0.5 + 0.5) * u_viewport;   // [px] window position
    vec2 d = (floor(win) + 0.5 - win) * u_pixel;               // [m] to the nearest pixel centre
    float slide = -(d.x * dot(in_normal, u_axis_u) + d.y * dot(in_normal, u_axis_w)) / max(c, 1e-6);
    slide = clamp(slide, -MAX_SLIDE * u_pixel.x, MAX_SLIDE * u_pixel.x);
    vec3 p = q + d.x * u_axis_u + d.y * u_axis_w + (slide + EPS * u_pixel.x) * u_sun;
    gl_Position = u_view_proj * vec4(p, 1.0);
    // back faces get no sun anyway, faces with enough fragments are counted by them: both are clipped away
    if (c <= 0.0 || totals[in_slot] >= u_probe_below) gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
    gl_PointSize = 1.0;
    v_slot = in_slot;
}
