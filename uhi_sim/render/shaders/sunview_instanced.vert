#version 430
// Sun view of instanced trees: one model, one record per tree (translation, scale, rotation about +z).
// The placement is `precise` (no fused multiply-add) and in the same order as
// TreeInstances.transform32, so instanced and merged draws rasterise bit-identical triangles.
uniform mat4 u_view_proj;
uniform uint u_id_base;             // id (+ 1) of instance 0's first face
uniform uint u_faces_per_instance;
in vec3 in_position;                // model frame, z up, trunk base at the origin
in uint in_face;                    // the model's face index on its provoking vertex (provoking_layout)
in vec4 in_place;                   // xyz: translation [m] (recentred), w: scale
in vec2 in_rot;                     // cos, sin of the rotation
flat out uint v_id;

void main() {
    precise vec3 r = vec3(in_rot.x * in_position.x - in_rot.y * in_position.y,
                          in_rot.y * in_position.x + in_rot.x * in_position.y, in_position.z);
    precise vec3 p = r * in_place.w + in_place.xyz;
    gl_Position = u_view_proj * vec4(p, 1.0);
    v_id = u_id_base + uint(gl_InstanceID) * u_faces_per_instance + in_face;
}
