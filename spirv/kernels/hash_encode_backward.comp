#version 450
// hash_encode_backward: scatters d(encoding) into the grid's parameter gradients,
// grads[vertex feature] += weight * d_enc. Mirrors reference::field::hash_encode_backward.
// Many points touch the same vertices, so the adds are atomic (grad_add.glsl): float atomics
// where the device has them (ATOMIC_FLOAT), else a compare-and-swap loop (ATOMIC_CAS); both
// sum in a varying order. FIXED_POINT accumulates in 64-bit integers instead, into a buffer
// fixed_to_float adds to the gradients: the same bits every run.
// SUBGROUP_MERGE (with ATOMIC_FLOAT): on the first MERGED_LEVELS levels, the coarse ones, the
// lanes of a subgroup whose points fall in one cell sum their corner contributions in
// registers first and one of them adds each sum: a training step's points are rays' consecutive
// samples, so neighbouring lanes share coarse cells, and their atomic adds to the few coarse
// entries were what both of lavapipe's worker threads queued on (README, "The compute core").
//
// Dispatch: one invocation per point, ceil(points / WG) workgroups.
// Bindings: 0 positions (read), 1 levels (read), 2 d_encoded (read, rows of in_stride floats),
//           3 grads (read-write; FIXED_POINT: the fixed-point accumulator).
// Specialization: 0 WG, 1 LEVELS, 2 FEATURES, 3 MERGED_LEVELS (SUBGROUP_MERGE only).
// Push: points, in_stride.
#extension GL_GOOGLE_include_directive : require
#define GRAD_BINDING 3
#include "grad_add.glsl"
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int LEVELS = 12;
layout(constant_id = 2) const int FEATURES = 2;
layout(local_size_x_id = 0) in;
#ifdef SUBGROUP_MERGE
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_arithmetic : require
layout(constant_id = 3) const int MERGED_LEVELS = 4;
#endif

layout(std430, set = 0, binding = 0) readonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 1) readonly buffer Levels { uvec4 levels[]; };
layout(std430, set = 0, binding = 2) readonly buffer DEnc { float d_enc[]; };

layout(push_constant) uniform Push {
    uint points;
    uint in_stride;
} pc;

#include "hash_grid.glsl"

#ifdef SUBGROUP_MERGE
// One pass per distinct cell among the pending lanes: the lanes in the first pending lane's
// cell share its 8 corners, so their sums go in with 8 x FEATURES atomic adds in all.
void scatter_merged(uvec4 level, uvec3 c, vec3 fr, float g[4], bool pending) {
    while (subgroupAny(pending)) {
        if (pending) {
            uvec3 lead = subgroupBroadcastFirst(c);
            if (all(equal(c, lead))) {
                pending = false;
                for (uint k = 0u; k < 8u; ++k) {
                    uint off;
                    float w;
                    cell_corner(level, uint(FEATURES), c, fr, k, off, w);
                    for (int f = 0; f < FEATURES; ++f) {
                        float sum = subgroupAdd(w * g[f]);
                        if (subgroupElect() && sum != 0.0) add(off + uint(f), sum);
                    }
                }
            }
        }
    }
}
#endif

void main() {
    uint p = gl_GlobalInvocationID.x;
    if (p >= pc.points) return;
    vec3 u = vec3(pos[3u * p], pos[3u * p + 1u], pos[3u * p + 2u]);
    for (int l = 0; l < LEVELS; ++l) {
        uvec4 level = levels[l];
        float g[4];
        bool any = false;
        for (int f = 0; f < FEATURES; ++f) {
            g[f] = d_enc[p * pc.in_stride + uint(l * FEATURES + f)];
            any = any || g[f] != 0.0;
        }
        uvec3 c;
        vec3 fr;
#ifdef SUBGROUP_MERGE
        if (l < MERGED_LEVELS) {
            level_cell(level, u, c, fr);
            scatter_merged(level, c, fr, g, any);
            continue;
        }
#endif
        if (!any) continue;
        level_cell(level, u, c, fr);
        for (uint k = 0u; k < 8u; ++k) {
            uint off;
            float w;
            cell_corner(level, uint(FEATURES), c, fr, k, off, w);
            if (w == 0.0) continue;
            for (int f = 0; f < FEATURES; ++f) add(off + uint(f), w * g[f]);
        }
    }
}
