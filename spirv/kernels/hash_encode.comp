#version 450
// hash_encode: multiresolution hash encoding of contracted positions (instant-ngp): per level
// the trilinear blend of the 8 cell vertices' features. Mirrors reference::field::hash_encode.
//
// Dispatch: one invocation per point, ceil(points / WG) workgroups.
// Bindings: 0 positions (read, 3 floats per point in [0,1]), 1 levels (read, uvec4 per level),
//           2 params (read), 3 encoded (write, rows of out_stride floats; levels x FEATURES used,
//           with FEATURES 1 and an odd count of levels the float after them is zeroed).
// Specialization: 0 WG, 1 LEVELS, 2 FEATURES. Push: points, out_stride.
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int LEVELS = 12;
layout(constant_id = 2) const int FEATURES = 2;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 1) readonly buffer Levels { uvec4 levels[]; };
// Read and written in pairs of floats: on lavapipe every storage access is a loop over the
// lanes, and a vec2 costs one loop where two floats cost two (with the hoisted cell and the
// masked hash of hash_grid.glsl, `bench micro`'s 65536 points took 56 ms instead of 60).
// The table starts every level at an even float (model::field_layout), rows have a multiple
// of 4 floats (mlp_layout's padding).
layout(std430, set = 0, binding = 2) readonly buffer Params { vec2 params[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Enc { vec2 enc[]; };

layout(push_constant) uniform Push {
    uint points;
    uint out_stride;
} pc;

#include "hash_grid.glsl"

void main() {
    uint p = gl_GlobalInvocationID.x;
    if (p >= pc.points) return;
    vec3 u = vec3(pos[3u * p], pos[3u * p + 1u], pos[3u * p + 2u]);
    uint row = p * pc.out_stride / 2u;
    float odd = 0.0;
    for (int l = 0; l < LEVELS; ++l) {
        uvec4 level = levels[l];
        uvec3 c;
        vec3 fr;
        level_cell(level, u, c, fr);
        vec4 acc = vec4(0.0);
        for (uint k = 0u; k < 8u; ++k) {
            uint off;
            float w;
            cell_corner(level, uint(FEATURES), c, fr, k, off, w);
            if (FEATURES == 1) {
                acc.x += w * params[off / 2u][off & 1u];
            } else {
                acc.xy += w * params[off / 2u];
                if (FEATURES == 4) acc.zw += w * params[off / 2u + 1u];
            }
        }
        if (FEATURES == 1) {
            // Two levels per pair.
            if ((l & 1) == 1) enc[row + uint(l / 2)] = vec2(odd, acc.x);
            else if (l == LEVELS - 1) enc[row + uint(l / 2)] = vec2(acc.x, 0.0);
            odd = acc.x;
        } else {
            enc[row + uint(l * FEATURES / 2)] = acc.xy;
            if (FEATURES == 4) enc[row + uint(l * FEATURES / 2) + 1u] = acc.zw;
        }
    }
}
