#version 430
// Which faces of one draw need probes (probe.comp): the sun-facing faces with fewer than
// u_probe_below fragments in this view, usually a small share of the scene. Their indices within the
// draw are appended to `selected`, and the indirect dispatch of probe.comp grows to cover them, so
// the probe pass runs dense over the selected faces instead of divergent over all of them.
layout(local_size_x = 256) in;
layout(std430, binding = 0) readonly buffer Totals { uint totals[]; };
layout(std430, binding = 3) readonly buffer Records { float rec[]; };    // PROBE_DTYPE: 13 words each
layout(std430, binding = 4) readonly buffer Instances { float inst[]; };  // x, y, z, scale, cos, sin
layout(std430, binding = 5) writeonly buffer Selected { uint selected[]; };
// one header per probe dispatch of a frame (count, then the indirect dispatch size x, y, z), all
// reset once per frame, so no write from the CPU has to wait for the device between draws
layout(std430, binding = 6) buffer Headers { uvec4 headers[]; };
uniform uint u_header;
// in the finer view (refinement) only the refined faces' counts are used: only they are probed
layout(std430, binding = 7) readonly buffer Wanted { uint wanted[]; };  // bit per slot
uniform uint u_use_wanted;
uniform uint u_n;                    // faces in the draw (all instances)
uniform uint u_first;                // plain draws: the draw's first record
uniform uint u_faces_per_instance;   // 0: a plain draw
uniform uint u_id_base;              // slot (id + 1) of the draw's first face
uniform vec3 u_sun;                  // unit vector toward the sun
uniform uint u_probe_below;

const uint WORDS = 13u;
const uint PROBE_GROUP = 64u;        // probe.comp's local size

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 256u + gl_LocalInvocationID.x;
    uint slot = u_id_base + i;
    if (i >= u_n) return;
    if (u_use_wanted != 0u && (wanted[slot >> 5] & (1u << (slot & 31u))) == 0u) return;  // not counted here
    if (totals[slot] >= u_probe_below) return;
    uint fpi = u_faces_per_instance;
    uint r = (u_first + (fpi == 0u ? i : i % fpi)) * WORDS;
    vec3 n = vec3(rec[r + 3u], rec[r + 4u], rec[r + 5u]);
    if (fpi != 0u) {
        uint k = (i / fpi) * 6u;
        vec2 rot = vec2(inst[k + 4u], inst[k + 5u]);
        precise vec3 nw = vec3(rot.x * n.x - rot.y * n.y, rot.y * n.x + rot.x * n.y, n.z);
        n = nw;
    }
    if (dot(n, u_sun) <= 0.0) return;  // back faces get no sun anyway
    uint at = atomicAdd(headers[u_header].x, 1u);
    selected[at] = i;
    atomicMax(headers[u_header].y, at / PROBE_GROUP + 1u);
}
