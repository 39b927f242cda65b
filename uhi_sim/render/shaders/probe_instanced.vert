#version 430
// probe.vert for instanced trees: the model's face centroid and normal are placed like the vertices
// in sunview_instanced.vert (`precise`, same order as TreeInstances.transform32), then probed alike.
layout(std430, binding = 0) readonly buffer Totals { uint totals[]; };
uniform mat4 u_view_proj;
uniform vec3 u_sun;
uniform float u_pixel;
uniform uint u_probe_below;
uniform uint u_id_base;
uniform uint u_faces_per_instance;
in vec3 in_centroid;       // model frame
in vec3 in_normal;
in uint in_slot;           // the model's face index
in vec4 in_place;
in vec2 in_rot;
flat out uint v_slot;

void main() {
    precise vec3 rc = vec3(in_rot.x * in_centroid.x - in_rot.y * in_centroid.y,
                           in_rot.y * in_centroid.x + in_rot.x * in_centroid.y, in_centroid.z);
    precise vec3 c_world = rc * in_place.w + in_place.xyz;
    precise vec3 normal = vec3(in_rot.x * in_normal.x - in_rot.y * in_normal.y,
                               in_rot.y * in_normal.x + in_rot.x * in_normal.y, in_normal.z);
    uint slot = u_id_base + uint(gl_InstanceID) * u_faces_per_instance + in_slot;
    float c = dot(normal, u_sun);
    float cc = max(c, 0.05);
    float slope = sqrt(max(1.0 - cc * cc, 0.0)) / cc;
    vec3 p = c_world + u_sun * (u_pixel * (1.0 + slope));
    gl_Position = u_view_proj * vec4(p, 1.0);
    if (c <= 0.0 || totals[slot] >= u_probe_below) gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
    gl_PointSize = 1.0;
    v_slot = slot;
}
