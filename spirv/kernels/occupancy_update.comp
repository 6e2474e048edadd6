#version 450
// occupancy_update: the occupancy grid of cleared sampling (reference::sampling), RES^3 cells
// over the contracted cube holding sigma_c. MODE 0 writes one contracted point per cell (its
// centre jittered by a hash of the optimiser step) for hash_encode and the density MLP;
// MODE 1 folds the density they produced into the grid: grid = max(DECAY * grid, sigma_c), with
// sigma_c = exp(min(raw + DENSITY_SHIFT, EXP_MAX)) as field_head computes it. Before step
// WARMUP the grid is left empty (the sampler stays uniform while the density is still noise).
// The render grid (render_skip) is the max over several probes per cell: one run per probe,
// each with its own salt in the jitter's hash, decay 1, warmup 0.
//
// A grid of more cells than a batch has rows is updated in chunks: cells first .. first + count,
// their points and density rows at 0 .. count.
//
// Dispatch: one invocation per cell of the chunk, ceil(count / WG) workgroups.
// Bindings: 0 positions (write, MODE 0: 3 floats per cell of the chunk), 1 density_out (read,
//           MODE 1: d_stride floats per cell of the chunk), 2 grid (read-write, RES^3 floats),
//           3 optim_state (read).
// Specialization: 0 WG, 1 RES, 2 MODE. Push: d_stride, warmup, decay, salt (0 in training),
// first, count.
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int RES = 32;
layout(constant_id = 2) const int MODE = 0;
layout(local_size_x_id = 0) in;

#include "field_head.glsl"

layout(std430, set = 0, binding = 0) writeonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 1) readonly buffer DensityOut { float d_out[]; };
layout(std430, set = 0, binding = 2) buffer Grid { float grid[]; };
layout(std430, set = 0, binding = 3) readonly buffer State { uint step; uint skipped; } st;

layout(push_constant) uniform Push {
    uint d_stride;
    uint warmup;
    float decay;
    uint salt;
    uint first;
    uint count;
} pc;

uint pcg(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

void main() {
    uint i = gl_GlobalInvocationID.x;
    uint c = pc.first + i;
    if (i >= pc.count || c >= uint(RES * RES * RES)) return;
    if (MODE == 0) {
        uint r = uint(RES);
        uvec3 v = uvec3(c % r, (c / r) % r, c / (r * r));
        uint h = pcg(c ^ pcg(st.step * 0x9E3779B9u ^ pc.salt));
        vec3 jitter = vec3(float(pcg(h) >> 8u), float(pcg(h + 1u) >> 8u), float(pcg(h + 2u) >> 8u)) / 16777216.0;
        vec3 q = (vec3(v) + jitter) / float(RES);
        pos[3u * i] = q.x;
        pos[3u * i + 1u] = q.y;
        pos[3u * i + 2u] = q.z;
    } else {
        if (st.step < pc.warmup) return;
        float sigma = exp(min(d_out[i * pc.d_stride] + DENSITY_SHIFT, DENSITY_EXP_MAX));
        grid[c] = max(pc.decay * grid[c], sigma);
    }
}
