#version 430
// Sun view: orthographic projection along the sun direction (matrix built in float64 on the CPU).
uniform mat4 u_view_proj;
in vec3 in_position;   // [m], recentred on the scene

void main() {
    gl_Position = u_view_proj * vec4(in_position, 1.0);
}
