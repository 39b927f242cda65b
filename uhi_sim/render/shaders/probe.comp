#version 430
// Probes for faces that cover no pixel centre, one invocation per face that probe_select.comp picked
// (sun-facing, fewer than u_probe_below fragments in this view; the default 1: none). Each tests
// PROBE_POINTS points spread over it in a symmetric pattern, so a sliver along a pixel row or column,
// which no pixel centre samples, is still sampled along its length.
//
// The depth buffer holds depths at pixel centres only, so each point is moved to the ray of its
// nearest pixel centre, staying in the face's plane (the plane's depth there is what a rasterised
// copy of the face would have had), then a hair toward the sun. A coplanar neighbour then ties (and
// passes, the test is <=), an occluder in front fails it, and no slope-scaled bias lets light leak
// through close occluders. The move along the sun is capped at MAX_SLIDE pixels for faces nearly
// edge-on to the sun. The test reads the finished depth buffer directly (24-bit values, the point's
// depth rounded to the same steps): no point is rasterised, so the cost is a few arithmetic
// operations per face, on every thread of the device.
//
// Face i of a draw has slot u_id_base + i. Plain draws read its record (PROBE_DTYPE: centroid,
// normal, edges v1 - v0 and v2 - v0; the slot field is not needed); instanced draws read the model's record and the tree's placement and place them like
// sunview_instanced.vert (`precise`, the order of TreeInstances.local_probes), so instanced and
// merged trees probe bit-identical points.
layout(local_size_x = 64) in;
layout(std430, binding = 1) buffer Hits { uint hits[]; };
layout(std430, binding = 3) readonly buffer Records { float rec[]; };    // PROBE_DTYPE: 13 words each
layout(std430, binding = 4) readonly buffer Instances { float inst[]; };  // x, y, z, scale, cos, sin
layout(std430, binding = 5) readonly buffer Selected { uint selected[]; };
layout(std430, binding = 6) readonly buffer Headers { uvec4 headers[]; };  // probe_select.comp's counts
uniform uint u_header;
uniform sampler2D u_depth;           // the tile's depth buffer
uniform mat4 u_view_proj;
uniform vec3 u_sun;                  // unit vector toward the sun (s)
uniform vec3 u_axis_u;               // world displacement (normal to s) per metre along each image axis
uniform vec3 u_axis_w;
uniform vec2 u_pixel;                // [m] pixel size along the two image axes (their own coordinates)
uniform ivec2 u_viewport;            // [px] tile width, height
uniform uint u_first;                // plain draws: the draw's first record
uniform uint u_faces_per_instance;   // 0: a plain draw
uniform uint u_id_base;              // slot (id + 1) of the draw's first face

const uint WORDS = 13u;
const float MAX_SLIDE = 16.0;  // [px of u] largest move along the sun direction
const float EPS = 0.02;        // [px of u] final push toward the sun
const float DEPTH_STEPS = 16777215.0;  // 2^24 - 1: the depth buffer's resolution
// barycentric weights of v1 and v2: the centroid, three points toward the corners, three toward
// the edge midpoints (mean = centroid, each stands for about a seventh of the face)
const vec2 PATTERN[7] = vec2[7](vec2(1.0 / 3.0, 1.0 / 3.0),
                                vec2(1.0 / 6.0, 1.0 / 6.0), vec2(2.0 / 3.0, 1.0 / 6.0), vec2(1.0 / 6.0, 2.0 / 3.0),
                                vec2(5.0 / 12.0, 5.0 / 12.0), vec2(1.0 / 6.0, 5.0 / 12.0), vec2(5.0 / 12.0, 1.0 / 6.0));

void main() {
    if (gl_GlobalInvocationID.x >= headers[u_header].x) return;
    uint i = selected[gl_GlobalInvocationID.x];
    uint slot = u_id_base + i;
    uint fpi = u_faces_per_instance;
    uint r = (u_first + (fpi == 0u ? i : i % fpi)) * WORDS;
    vec3 cen = vec3(rec[r], rec[r + 1u], rec[r + 2u]);
    vec3 normal = vec3(rec[r + 3u], rec[r + 4u], rec[r + 5u]);
    vec3 e1 = vec3(rec[r + 6u], rec[r + 7u], rec[r + 8u]);
    vec3 e2 = vec3(rec[r + 9u], rec[r + 10u], rec[r + 11u]);
    if (fpi != 0u) {
        uint k = (i / fpi) * 6u;
        vec4 place = vec4(inst[k], inst[k + 1u], inst[k + 2u], inst[k + 3u]);
        vec2 rot = vec2(inst[k + 4u], inst[k + 5u]);
        precise vec3 rc = vec3(rot.x * cen.x - rot.y * cen.y, rot.y * cen.x + rot.x * cen.y,
                               cen.z);
        precise vec3 cw = rc * place.w + place.xyz;
        precise vec3 nw = vec3(rot.x * normal.x - rot.y * normal.y, rot.y * normal.x + rot.x * normal.y, normal.z);
        precise vec3 a = vec3(rot.x * e1.x - rot.y * e1.y, rot.y * e1.x + rot.x * e1.y, e1.z) * place.w;
        precise vec3 b = vec3(rot.x * e2.x - rot.y * e2.y, rot.y * e2.x + rot.x * e2.y, e2.z) * place.w;
        cen = cw;
        normal = nw;
        e1 = a;
        e2 = b;
    }
    float c = dot(normal, u_sun);
    uint passed = 0u;
    for (int k = 0; k < 7; ++k) {
        vec2 bw = PATTERN[k];
        vec3 q = cen + (bw.x - 1.0 / 3.0) * e1 + (bw.y - 1.0 / 3.0) * e2;
        vec4 clip = u_view_proj * vec4(q, 1.0);
        vec2 win = (clip.xy / clip.w * 0.5 + 0.5) * vec2(u_viewport);  // [px] window position
        vec2 px = floor(win);
        if (px.x < 0.0 || px.y < 0.0 || px.x >= float(u_viewport.x) || px.y >= float(u_viewport.y)) continue;
        vec2 d = (px + 0.5 - win) * u_pixel;                            // [m] to the pixel centre
        float slide = -(d.x * dot(normal, u_axis_u) + d.y * dot(normal, u_axis_w)) / max(c, 1e-6);
        slide = clamp(slide, -MAX_SLIDE * u_pixel.x, MAX_SLIDE * u_pixel.x);
        vec3 p = q + d.x * u_axis_u + d.y * u_axis_w + (slide + EPS * u_pixel.x) * u_sun;
        vec4 cp = u_view_proj * vec4(p, 1.0);
        float z = cp.z / cp.w * 0.5 + 0.5;
        if (z < 0.0 || z > 1.0) continue;
        float stored = texelFetch(u_depth, ivec2(px), 0).r;
        if (floor(z * DEPTH_STEPS + 0.5) <= floor(stored * DEPTH_STEPS + 0.5)) passed += 1u;
    }
    if (passed > 0u) atomicAdd(hits[slot], passed);
}
