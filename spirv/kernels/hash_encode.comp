#version 450
// hash_encode: multiresolution hash encoding of contracted positions (instant-ngp): per level
// the trilinear blend of the 8 cell vertices' features. Mirrors reference::field::hash_encode.
//
// Dispatch: one invocation per point, ceil(points / WG) workgroups.
// Bindings: 0 positions (read, 3 floats per point in [0,1]), 1 levels (read, uvec4 per level),
//           2 params (read), 3 encoded (write, rows of out_stride floats; levels x FEATURES used).
// Specialization: 0 WG, 1 LEVELS, 2 FEATURES. Push: points, out_stride.
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int LEVELS = 12;
layout(constant_id = 2) const int FEATURES = 2;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 1) readonly buffer Levels { uvec4 levels[]; };
layout(std430, set = 0, binding = 2) readonly buffer Params { float params[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Enc { float enc[]; };

layout(push_constant) uniform Push {
    uint points;
    uint out_stride;
} pc;

#include "hash_grid.glsl"

void main() {
    uint p = gl_GlobalInvocationID.x;
    if (p >= pc.points) return;
    vec3 u = vec3(pos[3u * p], pos[3u * p + 1u], pos[3u * p + 2u]);
    for (int l = 0; l < LEVELS; ++l) {
        uvec4 level = levels[l];
        float acc[4] = float[4](0.0, 0.0, 0.0, 0.0);
        for (uint k = 0u; k < 8u; ++k) {
            uint off;
            float w;
            corner(level, uint(FEATURES), u, k, off, w);
            for (int f = 0; f < FEATURES; ++f) acc[f] += w * params[off + uint(f)];
        }
        for (int f = 0; f < FEATURES; ++f) enc[p * pc.out_stride + uint(l * FEATURES + f)] = acc[f];
    }
}
