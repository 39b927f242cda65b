#version 430
// probe.vert for instanced trees: the model's face centroid, normal and edges are placed like the
// vertices in sunview_instanced.vert (`precise`, same order as TreeInstances.transform32 and
// TreeInstances.local_probes), then probed exactly as in probe.vert. gl_InstanceID is the tree, so
// the probe point of the pattern comes from u_point (one draw per point).
layout(std430, binding = 0) readonly buffer Totals { uint totals[]; };
uniform mat4 u_view_proj;
uniform vec3 u_sun;        // unit vector toward the sun (s)
uniform vec3 u_axis_u;     // world displacement (normal to s) per metre along each image axis
uniform vec3 u_axis_w;
uniform vec2 u_pixel;      // [m] pixel size along the two image axes
uniform vec2 u_viewport;   // [px] tile width, height
uniform uint u_probe_below;
uniform uint u_id_base;
uniform uint u_faces_per_instance;
uniform int u_point;       // index into PATTERN
in vec3 in_centroid;       // model frame
in vec3 in_normal;
in vec3 in_e1;             // model frame, v1 - v0
in vec3 in_e2;
in uint in_slot;           // the model's face index
in vec4 in_place;
in vec2 in_rot;
flat out uint v_slot;

const float MAX_SLIDE = 16.0;  // [px of u] largest move along the sun direction
const float EPS = 0.02;        // [px of u] final push toward the sun
const vec2 PATTERN[7] = vec2[7](vec2(1.0 / 3.0, 1.0 / 3.0),
                                vec2(1.0 / 6.0, 1.0 / 6.0), vec2(2.0 / 3.0, 1.0 / 6.0), vec2(1.0 / 6.0, 2.0 / 3.0),
                                vec2(5.0 / 12.0, 5.0 / 12.0), vec2(1.0 / 6.0, 5.0 / 12.0), vec2(5.0 / 12.0, 1.0 / 6.0));

void main() {
    precise vec3 rc = vec3(in_rot.x * in_centroid.x - in_rot.y * in_centroid.y,
                           in_rot.y * in_centroid.x + in_rot.x * in_centroid.y, in_centroid.z);
    precise vec3 c_world = rc * in_place.w + in_place.xyz;
    precise vec3 normal = vec3(in_rot.x * in_normal.x - in_rot.y * in_normal.y,
                               in_rot.y * in_normal.x + in_rot.x * in_normal.y, in_normal.z);
    precise vec3 e1 = vec3(in_rot.x * in_e1.x - in_rot.y * in_e1.y, in_rot.y * in_e1.x + in_rot.x * in_e1.y, in_e1.z)
                      * in_place.w;
    precise vec3 e2 = vec3(in_rot.x * in_e2.x - in_rot.y * in_e2.y, in_rot.y * in_e2.x + in_rot.x * in_e2.y, in_e2.z)
                      * in_place.w;
    uint slot = u_id_base + uint(gl_InstanceID) * u_faces_per_instance + in_slot;
    float c = dot(normal, u_sun);
    vec2 b = PATTERN[u_point];
    vec3 q = c_world + (b.x - 1.0 / 3.0) * e1 + (b.y - 1.0 / 3.0) * e2;
    vec4 clip = u_view_proj * vec4(q, 1.0);
    vec2 win = (clip.xy / clip.w * 0.5 + 0.5) * u_viewport;
    vec2 d = (floor(win) + 0.5 - win) * u_pixel;
    float slide = -(d.x * dot(normal, u_axis_u) + d.y * dot(normal, u_axis_w)) / max(c, 1e-6);
    slide = clamp(slide, -MAX_SLIDE * u_pixel.x, MAX_SLIDE * u_pixel.x);
    vec3 p = q + d.x * u_axis_u + d.y * u_axis_w + (slide + EPS * u_pixel.x) * u_sun;
    gl_Position = u_view_proj * vec4(p, 1.0);
    if (c <= 0.0 || totals[slot] >= u_probe_below) gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
    gl_PointSize = 1.0;
    v_slot = slot;
}
